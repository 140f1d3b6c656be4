"""Deep flow (2.1)-(2.10) and the current (4.2)-(4.5) against independent answers."""
import numpy as np
import pytest

from model import kinematic as k


# largest Z^ = 1: W^ + 1 is still 1e-4 there (at Z^ = 10 W^ is -1 to double precision,
# which no residual check can see)
@pytest.mark.parametrize("Z", [1e-4, 3e-3, 0.02, 0.1, 0.5, 1.0])
def test_diffusion_equation_residual(Z):
    # (2.3) in hat units: dW/dZ = d2W/dX2. Central differences with steps eps have
    # truncation error ~ eps^2 W'''' ~ eps^2 / Z^2 relative; eps = 1e-3 sqrt(Z) keeps it,
    # and round-off (1e-16 / eps^2), below 1e-4 of the terms' scale.
    X = np.linspace(-0.95, -0.05, 19)
    e = 1e-3 * np.sqrt(Z)
    dWdZ = (k.vertical_velocity(X, Z + e * np.sqrt(Z)) - k.vertical_velocity(X, Z - e * np.sqrt(Z))) / (2 * e * np.sqrt(Z))
    d2W = (k.vertical_velocity(X + e, Z) - 2 * k.vertical_velocity(X, Z) + k.vertical_velocity(X - e, Z)) / e ** 2
    scale = np.abs(d2W).max() + np.abs(dWdZ).max() + 1e-300
    assert np.abs(dWdZ - d2W).max() / scale < 1e-4


@pytest.mark.parametrize("Z", [1e-3, 0.05, 1.0])
def test_no_flux_walls(Z):
    # (2.4): U = -dW/dX = 0 on both walls (exactly, by symmetry of the images / sines)
    assert abs(k.horizontal_velocity(-1.0, Z)) < 1e-9
    assert abs(k.horizontal_velocity(0.0, Z)) < 1e-9


@pytest.mark.parametrize("Z", [1e-4, 0.01, 0.3, 1.0])
def test_total_flux_is_minus_one(Z):
    # integral of W^ over [-1, 0] is -1 at every height; Gauss-Legendre with 400 nodes
    # resolves the Gaussian of width sqrt(Z) >= 0.01 to round-off
    xg, wg = np.polynomial.legendre.leggauss(400)
    if Z < 1e-3:  # concentrate nodes near the sink for very thin kernels
        X = -0.5 * (xg + 1) * 0.2
        inner = np.dot(wg * 0.1, k.vertical_velocity(X, Z))
        X2 = -0.2 - 0.5 * (xg + 1) * 0.8
        total = inner + np.dot(wg * 0.4, k.vertical_velocity(X2, Z))
    else:
        X = -0.5 * (xg + 1)
        total = np.dot(wg * 0.5, k.vertical_velocity(X, Z))
    assert total == pytest.approx(-1.0, abs=1e-9)


@pytest.mark.parametrize("Z", [0.002, 0.05, 0.2, 0.8])
def test_green_functions_match_series(Z):
    # both truncated to far below 1e-12: the two representations of one solution agree
    X = np.linspace(-1, 0, 41)
    Zs = np.full_like(X, Z)
    img = 1 - k._images(X, Zs, 40, "G")
    ser = k._series(X, Zs, 4000, "1+W")
    assert np.abs(img - ser).max() < 1e-10
    assert np.abs((X - k._images(X, Zs, 40, "phi")) - k._series(X, Zs, 4000, "J")).max() < 1e-10


@pytest.mark.parametrize("Z", [1e-3, 0.04, 2.0])
def test_streamfunction_derivatives(Z):
    # (2.6): dPsi/dX = -W and dPsi/dZ = U (hat units), central differences (error ~1e-7)
    X = np.linspace(-0.9, -0.1, 9)
    e = 1e-5
    dPdX = (k.streamfunction(X + e, Z) - k.streamfunction(X - e, Z)) / (2 * e)
    assert np.allclose(dPdX, -k.vertical_velocity(X, Z), atol=1e-6 * (1 + 1 / np.sqrt(Z)))
    ez = 1e-5 * Z
    dPdZ = (k.streamfunction(X, Z + ez) - k.streamfunction(X, Z - ez)) / (2 * ez)
    assert np.allclose(dPdZ, k.horizontal_velocity(X, Z), atol=1e-5 * (1 + 1 / Z))


def test_streamfunction_boundary_values():
    for Z in (1e-4, 0.1, 10.0):
        assert k.streamfunction(-1.0, Z) == pytest.approx(-1.0, abs=1e-10)
        assert k.streamfunction(0.0, Z) == pytest.approx(0.0, abs=1e-10)


@pytest.mark.parametrize("Z,J,X", [(0.02, 0.57109, -0.3327), (0.05, 0.39610, -0.4302),
                                   (0.1, 0.23756, -0.4836)])
def test_max_current_reference_values(Z, J, X):
    # PAPER-NOTES reference values (60 images), given to 5 and 4 decimals
    jm, xm = k.max_current(Z)
    assert jm == pytest.approx(J, abs=6e-6)
    assert xm == pytest.approx(X, abs=6e-5)


def series_current(X, Z, n=400):
    """J^ = X^ - Psi^0 from the cosine series, written here from (2.3) independently of
    model.kinematic: Psi^0 = X^ + 2 sum sin(n pi X^) exp(-(n pi)^2 Z^) / (n pi), so
    J^ = -2 sum sin(n pi X^) exp(-(n pi)^2 Z^) / (n pi). 400 terms: the tail is below
    exp(-(400 pi)^2 Z^) < 1e-300 for Z^ >= 1e-3."""
    m = np.arange(1, n + 1)[:, None] * np.pi
    X = np.atleast_1d(np.asarray(X, float))[None, :]
    return -2 * np.sum(np.sin(m * X) * np.exp(-m ** 2 * Z) / m, axis=0)


def test_max_current_is_the_maximum():
    # brute force over a fine X grid of the series (spacing 1e-5: J differs from its max
    # by < 1e-9)
    for Z in (0.003, 0.07, 0.4):
        X = np.linspace(-1, 0, 100001)
        J = series_current(X, Z)
        jm, xm = k.max_current(Z)
        assert jm == pytest.approx(J.max(), abs=1e-9)
        assert jm >= J.max() - 1e-12
        assert xm == pytest.approx(X[J.argmax()], abs=2e-5)


def test_current_nonnegative_and_limits():
    X = np.linspace(-1, 0, 201)
    for Z in (1e-4, 0.01, 0.2, 5.0):
        assert (k.current(X, Z) >= -1e-12).all()
    # Z^ -> 0: one Green function is exact up to exp(-1/4Z); its maximum is where G = 1,
    # X = -2 (Z ln(1/(pi Z)^1/2))^1/2, and J = X - erf(X / 2 Z^1/2) there (closed form)
    from scipy.special import erf
    Z = 1e-6
    xm0 = -2 * np.sqrt(Z * np.log(1 / np.sqrt(np.pi * Z)))
    jm, xm = k.max_current(Z)
    assert xm == pytest.approx(xm0, abs=1e-12)
    assert jm == pytest.approx(xm0 - erf(xm0 / (2 * np.sqrt(Z))), abs=1e-12)
    # Z^ -> infinity: one cosine term, J = -(2/pi) sin(pi X) exp(-pi^2 Z), max at X = -1/2
    jm, xm = k.max_current(10.0)
    assert jm == pytest.approx(2 / np.pi * np.exp(-np.pi ** 2 * 10), rel=1e-6)
    assert xm == pytest.approx(-0.5, abs=1e-9)


def test_inverse_of_max_current():
    # J^max from the brute-force maximum of the series (grid 2e-6: J^max to < 1e-10 of
    # itself), then inverted: Z^ back to 1e-6 relative (dJ^max/dZ^ is O(1) here)
    Z = np.array([1e-3, 0.01, 0.05, 0.2, 1.0])
    X = np.linspace(-1, 0, 500001)
    J = np.array([series_current(X, z).max() for z in Z])
    assert np.allclose(k.height_for_current(J), Z, rtol=1e-6)


def test_dimensional_horizontal_velocity_obeys_continuity():
    """U of DeepFlow against continuity dU/dX + dW/dZ = 0 by central differences: a
    wrong scale of U (K Q / L^2) or sign fails; differences of step 1e-6 m are accurate to
    1e-6 relative of the terms at Z >= 5 mm."""
    L, K, Q = 0.06, 1.3e-3, 6e-4
    f = k.DeepFlow(L, K, Q)
    X = np.linspace(-0.055, -0.005, 11)
    e = 1e-6
    for Z in (0.005, 0.02, 0.08):
        dU = (f.U(X + e, Z) - f.U(X - e, Z)) / (2 * e)
        dW = (f.W(X, Z + e) - f.W(X, Z - e)) / (2 * e)
        assert np.allclose(dU, -dW, rtol=1e-5, atol=1e-6 * np.abs(dW).max())


def test_dimensional_wrappers_side_and_bottom():
    L, K, Q = 0.06, 1e-3, 6e-4
    side = k.DeepFlow(L, K, Q)
    X = np.linspace(-L, 0, 601)
    # total downward flux through a cross-section is the outflow Q (per unit gap)
    assert np.trapezoid(side.W(X, 0.05), X) == pytest.approx(-Q, rel=1e-5)
    bottom = k.DeepFlow.from_outflow(L, K, 2 * Q, geometry="bottom")
    Xb = np.linspace(-L, L, 1201)
    assert np.trapezoid(bottom.W(Xb, 0.05), Xb) == pytest.approx(-2 * Q, rel=1e-5)
    # mirror symmetry about the axis: W even, U odd
    assert np.allclose(bottom.W(Xb, 0.03), bottom.W(-Xb, 0.03))
    assert np.allclose(bottom.U(Xb, 0.03), -bottom.U(-Xb, 0.03))
    assert side.hdot == pytest.approx(-Q / L)


@pytest.mark.parametrize("call", [
    lambda: k.vertical_velocity(-0.5, 0.0),
    lambda: k.vertical_velocity(-0.5, -1.0),
    lambda: k.current(0.5, 0.1),
    lambda: k.streamfunction(np.nan, 0.1),
    lambda: k.max_current(np.array([0.1, -0.1])),
    lambda: k.DeepFlow(-1.0, 1e-3, 1e-4),
    lambda: k.DeepFlow(0.06, 0.0, 1e-4),
    lambda: k.DeepFlow(0.06, 1e-3, np.nan),
    lambda: k.height_for_current(1.2),
])
def test_bad_input_names_parameter(call):
    with pytest.raises(ValueError, match=r"(Z\^|X\^|L|K|Q|J\^max) = "):
        call()


def test_image_sum_derivative_is_the_derivative_of_the_image_sum():
    """dG/dX of the image sum (used for U where the images are summed rather than the
    cosine series) against a central difference of the image sum of G itself: the sign and
    the factor of the derivative, at small Z where the image sum is the one used."""
    from model.kinematic import _images
    X = np.linspace(-0.95, -0.05, 19)
    Z = np.full_like(X, 0.02)
    h = 1e-6
    fd = (_images(X + h, Z, 3, "G") - _images(X - h, Z, 3, "G")) / (2 * h)
    # central difference error ~ h^2 G''' ~ 1e-12 x 1e4 here; 1e-6 relative is far above it
    assert _images(X, Z, 3, "dG") == pytest.approx(fd, rel=1e-6, abs=1e-9)


def test_dimensional_max_current_is_the_maximum_of_the_dimensional_current():
    """DeepFlow.max_current(Z) against a brute-force search of DeepFlow.J(X, Z) over a fine
    X grid at each height (the two share no scaling code: J goes through _hat, the maximum
    through its own Z K / L^2): the peak current in m^2/s and where it lies in m. The grid
    step is L/4000 and the current is flat at its peak, so the peak value agrees to ~1e-7
    relative and its position to a grid step."""
    L, K, Q = 0.03, 1.7e-3, 4e-4
    flow = k.DeepFlow(L, K, Q)
    X = np.linspace(-L, 0, 4001)
    for Z in (0.004, 0.02, 0.08):
        J = flow.J(X, np.full_like(X, Z))
        jm, xm = flow.max_current(Z)
        assert float(jm) == pytest.approx(J.max(), rel=1e-6)
        assert abs(float(xm) - X[np.argmax(J)]) <= 1.5 * L / 4000


def test_surface_tilt_of_one_mode_is_its_closed_form():
    """A flat surface descending with the deep flow: where the first cosine mode of
    W = -(Q/L) [1 + 2 sum cos(n pi X/L) exp(-n^2 pi^2 K Z / L^2)] dominates (a H >= 3,
    a = pi^2 K / L^2: the second mode is exp(-3 a H) <= 1e-4 of it), integrating
    dZs/dt = W(X, H(t)) with dH/dt = -Q/L gives Zs = -(2 L^2 / (pi^2 K)) cos(pi X/L)
    (e^{-a H} - e^{-a H0}) + const. The least-squares slope of cos(pi X/L) over [-L, 0] is
    24 / (pi^2 L) (its covariance with X/L, 2/pi^2, over the variance 1/12), so
    tan(alpha) = 48 L / (pi^4 K) (e^{-a H} - e^{-a H0}); the function fits the line to 81
    equally spaced points, whose slope of the cosine is 0.66 % below the continuous one,
    so that slope is taken on those points. The trapezoid rule then leaves < 1e-3."""
    from model.kinematic import surface_tilt
    L, K, Q = 0.03, 2e-3, 7e-4
    a = np.pi ** 2 * K / L ** 2
    H0 = 0.25
    H = np.array([0.20, 0.16, 3.0 / a])
    X = np.linspace(-L, 0.0, 81)
    cos_slope = abs(np.polyfit(X, np.cos(np.pi * X / L), 1)[0])
    assert cos_slope == pytest.approx(24 / (np.pi ** 2 * L), rel=0.01)
    closed = 2 * L ** 2 / (np.pi ** 2 * K) * cos_slope * (np.exp(-a * H) - np.exp(-a * H0))
    assert surface_tilt(L, K, Q, H0, H, n=2000) == pytest.approx(closed, rel=1e-3)
    # the tilt does not depend on the discharge (time and velocity scale together), and
    # a flat start has none
    assert surface_tilt(L, K, 2 * Q, H0, H, n=2000) == pytest.approx(closed, rel=1e-3)
    assert surface_tilt(L, K, Q, H0, [H0])[0] == 0.0
    with pytest.raises(ValueError, match="margin"):
        surface_tilt(L, K, Q, H0, H, margin=L)

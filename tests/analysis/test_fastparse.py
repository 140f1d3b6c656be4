"""The C number parser returns exactly what Python's float() (strtod) returns."""
import numpy as np
import pytest

from analysis import fastparse

pytestmark = pytest.mark.skipif(fastparse.build() is None, reason="no C compiler")


def test_matches_float_on_many_formats(rng):
    v = np.concatenate([rng.normal(size=2000) * 10.0 ** rng.integers(-30, 30, 2000),
                        rng.integers(-10 ** 6, 10 ** 6, 500).astype(float), [0.0, -0.0, 1e-320, 1.7e308]])
    toks = []
    for i, x in enumerate(v):
        f = ("{!r}", "{:g}", "{:.3e}", "{:.17g}", "{:.0f}", "{:+.6E}")[i % 6]
        toks.append(f.format(float(x)))
    toks += ["-0.0", "-0", "+0.0", "1" * 25, "0." + "3" * 30, "12345678901234567890123e-5", "nan", "-inf", "5.", ".5", "1e+05"]
    body = (" ".join(toks[:1000]) + " \n" + "\t".join(toks[1000:]) + "\n").encode()
    out = fastparse.parse(body, len(toks))
    ref = np.array([float(t) for t in toks])
    assert len(out) == len(ref)
    same = (out == ref) | (np.isnan(out) & np.isnan(ref))
    assert same.all(), [toks[i] for i in np.flatnonzero(~same)[:5]]
    # the sign of a negative zero survives (== cannot see it)
    assert np.signbit(out[toks.index("-0.0")]) and np.signbit(out[toks.index("-0")])
    assert not np.signbit(out[toks.index("+0.0")])


def test_rejects_garbage_and_counts():
    with pytest.raises(ValueError, match="not a number at byte 4"):
        fastparse.parse(b"1.0 abc 2.0", 3)
    assert len(fastparse.parse(b"1 2 3 4", 3)) == 4   # one more than expected reveals extras
    assert len(fastparse.parse(b"  \n ", 3)) == 0

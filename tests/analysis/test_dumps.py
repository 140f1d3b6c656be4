"""Dump readers: text, binary and MDAnalysis agree; bad files give clear errors."""
import numpy as np
import pytest

from analysis import dumps

from .synthetic import COLUMNS, make_frames, write_binary, write_text


@pytest.fixture
def frames(rng):
    return make_frames(rng, n_frames=4)


def test_text_and_binary_agree_with_changing_count(tmp_path, frames):
    write_text(tmp_path / "all.txt", frames)
    for i, (s, d) in enumerate(frames):
        write_binary(tmp_path / f"dump.{s}.bin", [(s, d)])
    t = list(dumps.read_frames(tmp_path / "all.txt"))
    b = list(dumps.read_frames(str(tmp_path / "dump.*.bin")))
    assert [f.step for f in t] == [f.step for f in b] == [s for s, _ in frames]
    assert [f.natoms for f in b] == [len(d) for _, d in frames]
    assert len(set(f.natoms for f in b)) == len(frames)   # the count changes every frame
    for ft, fb, (_, d) in zip(t, b, frames):
        assert np.array_equal(fb.data, d)                  # binary is exact
        assert np.allclose(ft.data, d, rtol=1e-15, atol=0)  # repr() round-trips doubles
        assert ft.box[0, 0] == -0.04                       # absolute coordinates kept


def test_any_column_order(tmp_path, frames):
    perm = [8, 4, 2, 0, 5, 7, 1, 3, 6]
    cols = tuple(COLUMNS[i] for i in perm)
    write_text(tmp_path / "p.txt", [(s, d[:, perm]) for s, d in frames], columns=cols)
    for f, (_, d) in zip(dumps.read_frames(tmp_path / "p.txt"), frames):
        assert np.allclose(f["x"], d[:, 2]) and np.allclose(f["vz"], d[:, 7])


def test_against_mdanalysis_fixed_count(tmp_path, rng):
    fr = make_frames(rng, n_frames=3, Q=1e-12)   # no outflow: a fixed count
    n = min(len(d) for _, d in fr)
    fr = [(s, d[:n]) for s, d in fr]
    write_text(tmp_path / "fixed.txt", fr)
    mine = list(dumps.read_frames(tmp_path / "fixed.txt"))
    theirs = list(dumps.mdanalysis_frames(tmp_path / "fixed.txt"))
    assert len(mine) == len(theirs) == 3
    for a, b in zip(mine, theirs):
        ia, ib = np.argsort(a["id"]), np.argsort(b["id"])
        # MDAnalysis stores float32 positions relative to the box corner: after shifting
        # back, agreement to float32 precision of the box size (6e-8 x 0.13 m ~ 1e-8 m),
        # and to 6e-8 relative for velocities and radii
        for c in ("x", "y", "z"):
            assert np.allclose(a[c][ia], b[c][ib], rtol=0, atol=2e-8)
        for c in ("vx", "vz", "radius"):
            assert np.allclose(a[c][ia], b[c][ib], rtol=2e-7, atol=1e-12)


def test_mdanalysis_refuses_changing_count(tmp_path, frames):
    write_text(tmp_path / "var.txt", frames)
    with pytest.raises(dumps.DumpError, match="var.txt"):
        list(dumps.mdanalysis_frames(tmp_path / "var.txt"))


def test_truncated_binary_names_file_and_frame(tmp_path, frames):
    write_binary(tmp_path / "multi.bin", frames)
    raw = (tmp_path / "multi.bin").read_bytes()
    (tmp_path / "cut.bin").write_bytes(raw[:-100])
    with pytest.raises(dumps.DumpError, match=r"cut\.bin: frame 3 \(step 3000\) is truncated"):
        list(dumps.read_frames(str(tmp_path / "cut.bin")))
    ok = list(dumps.read_frames(str(tmp_path / "cut.bin"), allow_partial_last=True))
    assert len(ok) == 3


def test_truncated_and_corrupt_text(tmp_path, frames):
    write_text(tmp_path / "t.txt", frames)
    txt = (tmp_path / "t.txt").read_text()
    (tmp_path / "cut.txt").write_text(txt[: len(txt) - 500])
    with pytest.raises(dumps.DumpError, match=r"cut\.txt: frame 3 \(step 3000\) is truncated"):
        list(dumps.read_frames(tmp_path / "cut.txt"))
    assert len(list(dumps.read_frames(tmp_path / "cut.txt", allow_partial_last=True))) == 3
    lines = txt.splitlines(keepends=True)
    del lines[20]   # a grain line missing inside frame 0
    (tmp_path / "bad.txt").write_text("".join(lines))
    with pytest.raises(dumps.DumpError, match=r"bad\.txt: frame 0 \(step 0\) is corrupt"):
        list(dumps.read_frames(tmp_path / "bad.txt"))


def test_empty_glob_and_missing_column(tmp_path, frames):
    with pytest.raises(dumps.DumpError, match="no file matches"):
        list(dumps.read_frames(str(tmp_path / "nothing.*.bin")))
    cols = ("id", "type", "x", "y", "z", "radius")
    write_text(tmp_path / "novel.txt", [(s, d[:, [0, 1, 2, 3, 4, 8]]) for s, d in frames[:1]], columns=cols)
    f = next(dumps.read_frames(tmp_path / "novel.txt"))
    with pytest.raises(dumps.DumpError, match="no column 'vx'"):
        f["vx"]


def test_text_blank_tail_empty_file_and_one_frame_per_file(tmp_path, frames):
    # trailing blank lines end the file cleanly; an empty file (a dump just created) has
    # no frames; one file per frame reads the same as one file holding them all
    write_text(tmp_path / "all.txt", frames)
    with open(tmp_path / "all.txt", "a") as fh:
        fh.write("\n\n   \n")
    (tmp_path / "empty.txt").write_bytes(b"")
    for s, d in frames:
        write_text(tmp_path / f"dump.{s}.txt", [(s, d)])
    whole = list(dumps.read_frames(tmp_path / "all.txt"))
    split = list(dumps.read_frames(str(tmp_path / "dump.*.txt")))
    assert list(dumps.read_frames(tmp_path / "empty.txt")) == []
    assert [f.step for f in whole] == [f.step for f in split] == [s for s, _ in frames]
    for a, b in zip(whole, split):
        assert np.array_equal(a.data, b.data)

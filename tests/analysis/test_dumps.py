"""Dump readers: text, binary and MDAnalysis agree; bad files give clear errors."""
import numpy as np
import pytest

from analysis import dumps

from analysis.synthetic import COLUMNS, make_frames, write_binary, write_text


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
    # trailing blank lines end the file cleanly; an empty file is an error (a frame lost)
    # unless it is the last of a run still writing; one file per frame reads the same as
    # one file holding them all
    write_text(tmp_path / "all.txt", frames)
    with open(tmp_path / "all.txt", "a") as fh:
        fh.write("\n\n   \n")
    (tmp_path / "empty.txt").write_bytes(b"")
    for s, d in frames:
        write_text(tmp_path / f"dump.{s}.txt", [(s, d)])
    whole = list(dumps.read_frames(tmp_path / "all.txt"))
    split = list(dumps.read_frames(str(tmp_path / "dump.*.txt")))
    with pytest.raises(dumps.DumpError, match="empty.txt: the file is empty"):
        list(dumps.read_frames(tmp_path / "empty.txt"))
    assert list(dumps.read_frames(tmp_path / "empty.txt", allow_partial_last=True)) == []
    assert [f.step for f in whole] == [f.step for f in split] == [s for s, _ in frames]
    for a, b in zip(whole, split):
        assert np.array_equal(a.data, b.data)


def test_garbage_token_is_an_error_not_nan(tmp_path, frames):
    write_text(tmp_path / "t.txt", frames)
    lines = (tmp_path / "t.txt").read_text().splitlines(keepends=True)
    parts = lines[12].split()
    parts[8] = "0.0005x"                     # the radius of grain 3 of frame 0 (9 header lines)
    lines[12] = " ".join(parts) + " \n"
    (tmp_path / "g.txt").write_text("".join(lines))
    with pytest.raises(dumps.DumpError, match=r"g\.txt: frame 0 \(step 0\): value 35 \(grain 3, column 8\) "
                                              r"is not a number: b'0.0005x'"):
        list(dumps.read_frames(tmp_path / "g.txt"))


@pytest.mark.parametrize("col", ["radius", "y"])
def test_non_finite_value_in_any_column(tmp_path, frames, col):
    bad = [(s, d.copy()) for s, d in frames]
    bad[2][1][5, COLUMNS.index(col)] = np.inf if col == "y" else np.nan
    write_binary(tmp_path / "b.bin", bad)
    write_text(tmp_path / "b.txt", bad)
    for f in ("b.bin", "b.txt"):
        with pytest.raises(dumps.DumpError, match=rf"frame 2 \(step 2000\): 1 non-finite values in column '{col}'"):
            list(dumps.read_frames(str(tmp_path / f)))


def test_text_cut_inside_header_or_last_number(tmp_path, frames):
    write_text(tmp_path / "t.txt", frames)
    txt = (tmp_path / "t.txt").read_text()
    last = txt.rindex("ITEM: TIMESTEP")
    # cut inside the last frame's header (after its box bounds started)
    head_cut = txt[: txt.index("ITEM: BOX BOUNDS", last) + 30]
    (tmp_path / "h.txt").write_text(head_cut)
    with pytest.raises(dumps.DumpError, match=r"h\.txt: frame 3 is truncated inside its header"):
        list(dumps.read_frames(tmp_path / "h.txt"))
    assert len(list(dumps.read_frames(tmp_path / "h.txt", allow_partial_last=True))) == 3
    # cut inside the very last number: the value count is complete, the value is wrong
    body_cut = txt.rstrip(" \n")[:-3]
    (tmp_path / "n.txt").write_text(body_cut)
    with pytest.raises(dumps.DumpError, match=r"n\.txt: frame 3 \(step 3000\) is truncated: .*the last line cut"):
        list(dumps.read_frames(tmp_path / "n.txt"))
    ok = list(dumps.read_frames(tmp_path / "n.txt", allow_partial_last=True))
    assert [f.step for f in ok] == [0, 1000, 2000]


def test_binary_negative_chunk_count_in_headers_and_frames(tmp_path, frames):
    write_binary(tmp_path / "m.bin", frames[:2])
    raw = bytearray((tmp_path / "m.bin").read_bytes())
    head = dumps._HEAD.size
    raw[head:head + 4] = (-5).to_bytes(4, "little", signed=True)   # frame 0, first chunk
    (tmp_path / "neg.bin").write_bytes(bytes(raw))
    for reader in (lambda p: list(dumps.read_frames(p)), dumps.frame_headers):
        with pytest.raises(dumps.DumpError, match=r"neg\.bin: frame 0 \(step 0\) is corrupt \(chunk count -5\)"):
            reader(str(tmp_path / "neg.bin"))


def test_empty_file_inside_a_run_and_changing_columns(tmp_path, frames):
    for s, d in frames:
        write_text(tmp_path / f"dump.{s}.txt", [(s, d)])
    (tmp_path / "dump.1000.txt").write_bytes(b"")
    with pytest.raises(dumps.DumpError, match=r"dump\.1000\.txt: the file is empty"):
        list(dumps.read_frames(str(tmp_path / "dump.*.txt")))
    write_text(tmp_path / "dump.1000.txt", [(1000, frames[1][1][:, :8])], columns=COLUMNS[:8])
    with pytest.raises(dumps.DumpError, match=r"dump\.1000\.txt: frame at step 1000 has columns .* the first frame had"):
        list(dumps.read_frames(str(tmp_path / "dump.*.txt")))


def test_frame_headers_agree_with_frames(tmp_path, frames):
    write_binary(tmp_path / "m.bin", frames)
    write_text(tmp_path / "m.txt", frames)
    for f in ("m.bin", "m.txt"):
        h = dumps.frame_headers(str(tmp_path / f))
        assert h.tolist() == [[s, len(d)] for s, d in frames]

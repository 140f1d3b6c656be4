"""Benchmarks, each ratio measured within this one run (the machines are noisy):

    python scripts/bench.py [--quick] [--skip-dem]

- model: one full layer solution (basal discharge, ODE, surface, streamfunction on a
  200 x 100 grid), target < 50 ms; max_current for 1,000 values of Z^, target < 100 ms.
- readers: particle records per second end to end (read + bin) for text and binary
  dumps of 21,000-grain frames, beside MDAnalysis reading the same text frames; targets
  2.5e6 (text), 1e7 (binary) on one core, binary >= 20x MDAnalysis; peak memory of a
  streamed coarse-graining of 1e8 records, target < 1 GB.
- DEM: particle-steps per second per core on the demo case with 1 and 2 MPI ranks, the
  speed-up (target >= 1.85x; the fastest of 10 alternating runs on each side) at the start
  of the drain and half-way through it, and the share of the run spent writing dumps (< 5 %).
Writes bench/out/results.json.
"""
from __future__ import annotations

import argparse
import json
import math
import re
import subprocess
import sys
import time

import numpy as np

from scripts.silo_io import ROOT, atomic_json


OUT = ROOT / "bench" / "out"


def best_of(fn, n=5):
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return min(ts)


def bench_model():
    from model import avalanche, calibrate, kinematic
    m = avalanche.AvalancheModel(L=0.06, K=calibrate.PAPER_LAMBDA * 3.5e-3, Q=680e-6, B=3.5e-3, D=5e-4,
                                 mu_w=math.tan(math.radians(13.1)), mu0=0.38, chi=1.21)
    XX, ZZ = np.meshgrid(np.linspace(-0.06, 0, 200), np.linspace(1e-3, 0.15, 100))

    def layer():
        sol = m.solve(0.1)
        m.streamfunction(XX, ZZ, 0.1, sol)
    layer()
    Z = np.logspace(-4, 1, 1000)
    kinematic.max_current(Z)
    t_layer = best_of(layer)
    t_max = best_of(lambda: kinematic.max_current(Z))
    return {"layer_solution_s": t_layer, "layer_target_s": 0.05, "layer_ratio": 0.05 / t_layer,
            "max_current_1000_s": t_max, "max_current_target_s": 0.1, "max_current_ratio": 0.1 / t_max}


def _frames(n_grains=21000, n_frames=12, seed=5):
    from analysis.synthetic import make_frames
    rng = np.random.default_rng(seed)
    fr = make_frames(rng, L=0.04, B=0.007, H0=0.16, n_frames=n_frames, Q=1e-12)
    n = min(n_grains, min(len(d) for _, d in fr))
    return [(s, d[:n]) for s, d in fr]


def bench_readers(quick):
    from analysis import dumps
    from analysis.grid import Accumulator, Grid
    from analysis.synthetic import write_binary, write_text
    OUT.mkdir(parents=True, exist_ok=True)
    frames = _frames(n_frames=6 if quick else 12)
    nrec = sum(len(d) for _, d in frames)
    write_text(OUT / "frames.txt", frames, liggghts_format=True)
    for s, d in frames:
        write_binary(OUT / f"dump.{s}.bin", [(s, d)], chunks=2)
    grid = Grid.regular(-0.04, 0.0, 0.0, 0.16, 0.001, 0.001, 0.007)

    def run(pattern):
        acc = Accumulator(grid, "bins")
        for f in dumps.read_frames(pattern):
            vol = 4 / 3 * np.pi * f["radius"] ** 3
            acc.add(f["x"], f["z"], f["vx"], f["vz"], vol)
    # warm the page cache once, then best of 3
    run(str(OUT / "frames.txt"))
    t_txt = best_of(lambda: run(str(OUT / "frames.txt")), 3)
    t_bin = best_of(lambda: run(str(OUT / "dump.*.bin")), 3)

    def mda():
        for _ in dumps.mdanalysis_frames(OUT / "frames.txt"):
            pass
    t_mda = best_of(mda, 1)
    r = {"records": nrec, "text_records_per_s": nrec / t_txt, "binary_records_per_s": nrec / t_bin,
         "mdanalysis_records_per_s": nrec / t_mda}
    r.update(text_ratio=r["text_records_per_s"] / 2.5e6, binary_ratio=r["binary_records_per_s"] / 1e7,
             binary_over_mdanalysis=r["binary_records_per_s"] / r["mdanalysis_records_per_s"],
             binary_over_mdanalysis_target=20.0)
    # peak memory of a streamed coarse-graining of 1e8 records (the binary frames, re-read)
    n_total = 1e7 if quick else 1e8
    reps = int(math.ceil(n_total / nrec))
    code = f"""
import resource, sys, numpy as np
sys.path.insert(0, {str(ROOT)!r})
from analysis import dumps
from analysis.grid import Accumulator, Grid
files = sorted(__import__('glob').glob({str(OUT / 'dump.*.bin')!r})) * {reps}
acc = Accumulator(Grid.regular(-0.04, 0.0, 0.0, 0.16, 0.001, 0.001, 0.007), 'bins')
n = 0
for f in dumps.read_frames(files):
    acc.add(f['x'], f['z'], f['vx'], f['vz'], 4 / 3 * np.pi * f['radius'] ** 3)
    n += f.natoms
print(n, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""
    t0 = time.time()
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    n, rss_kb = out.stdout.split()
    r.update(stream_records=int(n), stream_peak_rss_MB=int(rss_kb) / 1024, stream_target_MB=1024,
             stream_seconds=time.time() - t0, memory_ratio=1024 / (int(rss_kb) / 1024))
    return r


def _loop_stats(log_text):
    loops = [(float(a), int(b), int(c)) for a, b, c in
             re.findall(r"Loop time of (\S+) on \d+ procs for (\d+) steps with (\d+) atoms", log_text)]
    outp = [float(x) for x in re.findall(r"Outpt\s+time \(%\) = (\S+) \(", log_text)]
    return loops, outp


def _output_share(base, outp, loop_t, steps, dump_every):
    """Time spent writing one dump frame over the run time between two frames (the dump
    interval of the case): the share of a production run spent on output."""
    frames = len(list((base / "dumps").glob("dump.*.bin")))
    if not frames or not outp:
        return None
    return sum(outp) / frames / (loop_t / steps * dump_every)


def _prepare_dem(case):
    """A run directory with the case's settled bed (``restart/filled.restart``) and a
    restart half-way through the drain (``restart/mid.restart``), taken from
    ``runs/<case>`` when it was run with the same deck, else computed here once."""
    import shutil
    from dem_cases.case import load_case
    from dem_cases.render import deck_text, render
    from dem_cases.run import Runner, liggghts_command, step_of
    base = OUT / ("dem" if case == "demo" else f"dem-{case}")
    run = ROOT / "runs" / case
    spec = load_case(ROOT / f"dem_cases/cases/{case}.toml")
    deck = deck_text(spec)
    if (base / "in.silo").is_file() and (base / "in.silo").read_text() != deck:
        shutil.rmtree(base)    # the deck changed: its restarts no longer belong to it
    same_deck = (run / "in.silo").is_file() and (run / "in.silo").read_text() == deck
    if not (base / "fill.json").is_file():
        render(spec, base)
        if same_deck and (run / "fill.json").is_file():
            # reuse the run's settled bed (same deck): the benchmark times the drain only
            shutil.copy(run / "restart" / "filled.restart", base / "restart" / "filled.restart")
            shutil.copy(run / "fill.json", base / "fill.json")
        else:
            Runner(base, 2).fill()
    fill = json.loads((base / "fill.json").read_text())
    if not (base / "mid.json").is_file():
        if same_deck and (run / "dumps.done").is_file():
            end = json.loads((run / "run.json").read_text())["end_step"]
            src = min(run.glob("restart/drain.*.restart"),
                      key=lambda f: abs(step_of(f) - 0.5 * (fill["step"] + end)))
        else:
            half = json.loads((base / "case.json").read_text())["derived"]["drain_steps"] // 2
            print(f"  DEM: draining {case} half-way for the mid-drain restart ({half} steps)", flush=True)
            cmd = liggghts_command(2, "in.silo", {"stage": 2, "restart_file": "restart/filled.restart",
                                                  "end_step": fill["step"] + half, "n_stop": 0}, "log.bench.prep")
            subprocess.run(cmd, cwd=base, capture_output=True, text=True, errors="replace", check=True)
            src = max(base.glob("restart/drain.*.restart"), key=step_of)
        shutil.copy(src, base / "restart" / "mid.tmp")
        (base / "restart" / "mid.tmp").replace(base / "restart" / "mid.restart")
        atomic_json(base / "mid.json", {"step": step_of(src), "source": str(src)})
    mid = json.loads((base / "mid.json").read_text())
    return base, {"start": ("filled.restart", fill["step"]), "mid": ("mid.restart", mid["step"])}


def _timed_run(base, np_, restart, start_step, steps, dump_every):
    from dem_cases.run import liggghts_command
    for f in (base / "dumps").glob("dump.*.bin"):
        f.unlink()
    for f in (base / "restart").glob("drain.*"):
        f.unlink()
    cmd = liggghts_command(np_, "in.silo", {"stage": 2, "restart_file": f"restart/{restart}",
                                            "end_step": start_step + steps, "n_stop": 0},
                           f"log.bench.{np_}")
    p = subprocess.run(cmd, cwd=base, capture_output=True, text=True, errors="replace")
    if p.returncode != 0:
        raise SystemExit(f"bench: liggghts failed with {np_} ranks:\n{p.stdout[-2000:]}")
    loops, outp = _loop_stats(p.stdout)
    loop_t = sum(t for t, _, _ in loops)
    rate = sum(s * n for _, s, n in loops) / loop_t
    return rate, loops[-1][2], _output_share(base, outp, loop_t, sum(s for _, s, _ in loops), dump_every)


def bench_dem(steps, reps, case="demo"):
    """Speed-up of 2 ranks over 1 at the start of the drain and half-way through it."""
    base, points = _prepare_dem(case)
    dump_every = json.loads((base / "case.json").read_text())["derived"]["dump_every"]
    out = {"steps": steps, "repeats": reps, "case": case, "speedup_target": 1.85, "output_target": 0.05}
    for name, (restart, step0) in points.items():
        rates, share, grains = {1: [], 2: []}, {}, 0
        # alternate 1, 2, 1, 2, ... ranks and keep the fastest run of each: the machine's
        # speed drifts by tens of per cent over minutes, and a drift or a background process
        # only ever slows a run down, so the fastest of many short alternating runs is the
        # cleanest estimate of each side of the ratio
        for np_ in (1, 2) * reps:
            rate, grains, sh = _timed_run(base, np_, restart, step0, steps, dump_every)
            print(f"  DEM {name} of the drain, {np_} rank(s): {rate:.3g} particle-steps/s", flush=True)
            if rate >= max(rates[np_], default=0):
                share[np_] = sh
            rates[np_].append(rate)
        best = {k: max(v) for k, v in rates.items()}
        pairs = [b / a for a, b in zip(rates[1], rates[2])]   # each 2-rank run over the 1-rank run before it
        out[name] = {"step": step0, "grains": grains,
                     "one_rank_particle_steps_per_s": best[1],
                     "two_ranks_particle_steps_per_s_per_core": best[2] / 2,
                     "one_rank_runs": rates[1], "two_rank_runs": rates[2],
                     "speedup_2_over_1": best[2] / best[1], "speedup_ratio": best[2] / best[1] / 1.85,
                     "speedup_adjacent_pairs_min_max": [min(pairs), max(pairs)],
                     "output_share_1_rank": share[1], "output_share_2_ranks": share[2]}
    return out


def main():
    ap = argparse.ArgumentParser(description="Benchmarks of the harness")
    ap.add_argument("--quick", action="store_true", help="smaller sizes (a smoke run)")
    ap.add_argument("--skip-dem", action="store_true")
    ap.add_argument("--dem-case", default="demo",
                    help="case of the DEM benchmark (default demo, the case of the target)")
    ap.add_argument("--dem-only", action="store_true", help="only the DEM benchmark")
    ap.add_argument("--dem-steps", type=int, default=3000, help="steps per DEM run (default 3000)")
    ap.add_argument("--dem-repeats", type=int, default=10,
                    help="alternating runs per rank count (default 10)")
    a = ap.parse_args()
    results = {}
    if not a.dem_only:
        bench_non_dem(results, a.quick)
    if not a.skip_dem:
        import shutil as _sh
        if _sh.which("liggghts"):
            d = results["dem"] = bench_dem(2000 if a.quick else a.dem_steps, 2 if a.quick else a.dem_repeats,
                                           a.dem_case)
            for name in ("start", "mid"):
                e = d[name]
                print(f"DEM {a.dem_case} case, {name} of the drain ({e['grains']} grains, {d['steps']} steps): "
                      f"1 rank {e['one_rank_particle_steps_per_s']:.3g} particle-steps/s; 2 ranks "
                      f"{e['two_ranks_particle_steps_per_s_per_core']:.3g} per core; speed-up "
                      f"{e['speedup_2_over_1']:.2f}x (target 1.85x; fastest of {d['repeats']} alternating runs "
                      f"each, adjacent pairs {e['speedup_adjacent_pairs_min_max'][0]:.2f}-"
                      f"{e['speedup_adjacent_pairs_min_max'][1]:.2f}x); dump share {_pct(e['output_share_2_ranks'])} "
                      f"(target < 5 %)")
    name = "results.json" if a.dem_case == "demo" and not a.dem_only else f"results-{a.dem_case}.json"
    atomic_json(OUT / name, results)
    print(f"results: {OUT / name}")


def _pct(x):
    return "n/a" if x is None else f"{x:.2%}"


def bench_non_dem(results, quick):
    results["model"] = m = bench_model()
    print(f"model: layer solution {m['layer_solution_s'] * 1e3:.1f} ms (target 50 ms, ratio {m['layer_ratio']:.1f}x); "
          f"max_current x1000 {m['max_current_1000_s'] * 1e3:.1f} ms (target 100 ms, ratio {m['max_current_ratio']:.1f}x)")
    r = results["readers"] = bench_readers(quick)
    print(f"readers ({r['records']} records, read + bin): text {r['text_records_per_s']:.3g}/s "
          f"(target 2.5e6, ratio {r['text_ratio']:.2f}); binary {r['binary_records_per_s']:.3g}/s "
          f"(target 1e7, ratio {r['binary_ratio']:.2f}); MDAnalysis {r['mdanalysis_records_per_s']:.3g}/s; "
          f"binary/MDAnalysis {r['binary_over_mdanalysis']:.0f}x (target 20x)")
    print(f"streaming {r['stream_records']:.2g} records: peak RSS {r['stream_peak_rss_MB']:.0f} MB "
          f"(target < 1024 MB) in {r['stream_seconds']:.0f} s")


if __name__ == "__main__":
    main()

"""Benchmarks, each ratio measured within this one run (the machines are noisy):

    python scripts/bench.py [--quick] [--skip-dem]

- model: one full layer solution (basal discharge, ODE, surface, streamfunction on a
  200 x 100 grid), target < 50 ms; max_current for 1,000 values of Z^, target < 100 ms.
- readers: particle records per second end to end (read + bin) for text and binary
  dumps of 21,000-grain frames, beside MDAnalysis reading the same text frames; targets
  2.5e6 (text), 1e7 (binary) on one core, binary >= 20x MDAnalysis; peak memory of a
  streamed coarse-graining of 1e8 records, target < 1 GB.
- DEM: particle-steps per second per core on the demo case with 1 and 2 MPI ranks, the
  speed-up (target >= 1.85x; the fastest of 5 alternating runs on each side) and the share
  of the run spent writing dumps (< 5 %).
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

from silo_io import ROOT, atomic_json


OUT = ROOT / "bench" / "out"


def best_of(fn, n=5):
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return min(ts)


def bench_model():
    from model import avalanche, kinematic
    m = avalanche.AvalancheModel(L=0.06, K=0.26 * 3.5e-3, Q=680e-6, B=3.5e-3, D=5e-4,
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
    from tests.analysis.synthetic import make_frames
    rng = np.random.default_rng(seed)
    fr = make_frames(rng, L=0.04, B=0.007, H0=0.16, n_frames=n_frames, Q=1e-12)
    n = min(n_grains, min(len(d) for _, d in fr))
    return [(s, d[:n]) for s, d in fr]


def bench_readers(quick):
    from analysis import dumps
    from analysis.grid import Accumulator, Grid
    from tests.analysis.synthetic import write_binary, write_text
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
    outp = [float(x) for x in re.findall(r"Outpt\s+time \(%\) = \S+ \((\S+)\)", log_text)]
    return loops, outp


def bench_dem(steps, reps, case="demo"):
    import shutil
    from dem_cases.case import load_case
    from dem_cases.render import render
    from dem_cases.run import Runner, liggghts_command
    base = OUT / ("dem" if case == "demo" else f"dem-{case}")
    if not (base / "fill.json").is_file():
        render(load_case(ROOT / f"dem_cases/cases/{case}.toml"), base)
        demo = ROOT / "runs" / case
        if (demo / "fill.json").is_file() and (demo / "in.silo").read_text() == (base / "in.silo").read_text():
            # reuse the demo's settled bed (same deck): the benchmark times the drain only
            shutil.copy(demo / "restart" / "filled.restart", base / "restart" / "filled.restart")
            shutil.copy(demo / "fill.json", base / "fill.json")
        else:
            Runner(base, 2).fill()
    fill = json.loads((base / "fill.json").read_text())
    res, rates = {}, {1: [], 2: []}
    # alternate 1, 2, 1, 2, ... ranks and keep the fastest run of each: the machine's speed
    # drifts by tens of per cent over minutes, and any drift or a background process only
    # ever slows a run down, so the fastest of several alternating runs is the cleanest
    # estimate of each side of the ratio
    for np_ in (1, 2) * reps:
        for f in (base / "dumps").glob("dump.*.bin"):
            f.unlink()
        for f in (base / "restart").glob("drain.*"):
            f.unlink()
        cmd = liggghts_command(np_, "in.silo", {"stage": 2, "restart_file": "restart/filled.restart",
                                                "end_step": fill["step"] + steps, "n_stop": 0},
                               f"log.bench.{np_}")
        t0 = time.time()
        p = subprocess.run(cmd, cwd=base, capture_output=True, text=True)
        wall = time.time() - t0
        if p.returncode != 0:
            raise SystemExit(f"bench: liggghts failed with {np_} ranks:\n{p.stdout[-2000:]}")
        loops, outp = _loop_stats(p.stdout)
        loop_t = sum(t for t, _, _ in loops)
        psteps = sum(s * n for _, s, n in loops)
        rates[np_].append(psteps / loop_t)
        print(f"  DEM {np_} rank(s): {psteps / loop_t:.3g} particle-steps/s", flush=True)
        if np_ in res and res[np_]["particle_steps_per_s"] >= psteps / loop_t:
            continue
        res[np_] = {"loop_s": loop_t, "wall_s": wall, "particle_steps": psteps,
                    "particle_steps_per_s": psteps / loop_t,
                    "output_share": float(np.average(outp, weights=[t for t, _, _ in loops]) / 100) if outp else None}
    speedup = res[2]["particle_steps_per_s"] / res[1]["particle_steps_per_s"]
    # the ratio of each 2-rank run to the 1-rank run just before it, as a spread
    pairs = [b / a for a, b in zip(rates[1], rates[2])]
    return {"steps": steps, "grains": fill["atoms"], "repeats": reps,
            "one_rank_particle_steps_per_s": res[1]["particle_steps_per_s"],
            "two_ranks_particle_steps_per_s_per_core": res[2]["particle_steps_per_s"] / 2,
            "one_rank_runs": rates[1], "two_rank_runs": rates[2],
            "speedup_2_over_1": speedup, "speedup_target": 1.85, "speedup_ratio": speedup / 1.85,
            "speedup_adjacent_pairs_min_max": [min(pairs), max(pairs)],
            "output_share_1_rank": res[1]["output_share"], "output_share_2_ranks": res[2]["output_share"],
            "output_target": 0.05}


def main():
    ap = argparse.ArgumentParser(description="Benchmarks of the harness")
    ap.add_argument("--quick", action="store_true", help="smaller sizes (a smoke run)")
    ap.add_argument("--skip-dem", action="store_true")
    ap.add_argument("--dem-case", default="demo",
                    help="case of the DEM benchmark (default demo, the case of the target)")
    ap.add_argument("--dem-only", action="store_true", help="only the DEM benchmark")
    a = ap.parse_args()
    results = {}
    if not a.dem_only:
        bench_non_dem(results, a.quick)
    if not a.skip_dem:
        import shutil as _sh
        if _sh.which("liggghts"):
            d = results["dem"] = bench_dem(2000 if a.quick else 6000, 2 if a.quick else 5, a.dem_case)
            print(f"DEM {a.dem_case} case ({d['grains']} grains, {d['steps']} steps): 1 rank "
                  f"{d['one_rank_particle_steps_per_s']:.3g} particle-steps/s; 2 ranks "
                  f"{d['two_ranks_particle_steps_per_s_per_core']:.3g} per core; speed-up "
                  f"{d['speedup_2_over_1']:.2f}x (target 1.85x; fastest of {d['repeats']} alternating runs each, "
                  f"adjacent pairs {d['speedup_adjacent_pairs_min_max'][0]:.2f}-{d['speedup_adjacent_pairs_min_max'][1]:.2f}x); dump share {d['output_share_2_ranks']:.1%} "
                  f"(target < 5 %)")
    name = "results.json" if a.dem_case == "demo" and not a.dem_only else f"results-{a.dem_case}.json"
    atomic_json(OUT / name, results)
    print(f"results: {OUT / name}")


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

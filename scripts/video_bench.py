#!/usr/bin/env python3
"""Clip benchmark: `linesplat video` against `linesplat vectorize` on each frame, scored by the
project benchmark (score.py per frame, video_ids.py for stroke identity).

For each clip of a video set (files NAME_cC_fFFF.png, as ../shared/bench/data/video has, or a
folder `gen_data.py --seed N --only video` wrote), back to back on the same machine:
  1. `vectorize` on every frame (the time is the sum over frames);
  2. `video` with the geometric tracker;
  3. `video --tracker unmoved` (each frame starts from the last one's strokes, unmoved).
Per run it prints per-frame CD and PSNR (means over the clip's frames), id_consistency,
ids_per_gt and the time, and for `video` the ratio to the vectorize sum.

Usage: python3 scripts/video_bench.py --bin target/release/linesplat --data ../shared/bench/data/video \
       --bench ../shared/bench --python .bench-venv/bin/python [--out /tmp/video-bench]
Runs the CPU backend. Nothing is written inside --data or --bench.
"""

import argparse
import csv
import glob
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time


def run(cmd):
    t = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t


def score(py, bench, pred, gt):
    subprocess.run([py, os.path.join(bench, "score.py"), "--pred-dir", pred, "--gt-dir", gt],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rows = list(csv.DictReader(open(os.path.join(pred, "score.csv"))))
    ids = subprocess.run([py, os.path.join(bench, "video_ids.py"), "--pred-dir", pred, "--gt-dir", gt],
                         check=True, capture_output=True, text=True).stdout
    per_clip = {}
    for m in re.finditer(r"clip (\d+): .*?id consistency ([0-9.]+), ids per GT stroke ([0-9.]+)", ids):
        per_clip[m.group(1)] = (float(m.group(2)), float(m.group(3)))
    return rows, per_clip


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--bench", required=True)
    ap.add_argument("--python", default=sys.executable)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    out = a.out or tempfile.mkdtemp(prefix="video-bench-")
    frames = sorted(glob.glob(os.path.join(a.data, "*_c*_f*.png")))
    clips = sorted({re.search(r"_c(\d+)_f", os.path.basename(f)).group(1) for f in frames})
    print(f"| clip | run | CD [px] | PSNR [dB] | id_consistency | ids_per_gt | time [s] | / vectorize |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for c in clips:
        mine = [f for f in frames if re.search(rf"_c{c}_f", os.path.basename(f))]
        src = os.path.join(out, f"c{c}", "frames")
        os.makedirs(src, exist_ok=True)
        for f in mine:
            shutil.copy(f, src)
        runs = {}
        pred = os.path.join(out, f"c{c}", "vectorize")
        os.makedirs(pred, exist_ok=True)
        t = 0.0
        for f in mine:
            stem = os.path.splitext(os.path.basename(f))[0]
            t += run([a.bin, "vectorize", f, "-o", os.path.join(pred, stem + ".svg"), "--json",
                      os.path.join(pred, stem + ".json"), "--backend", "cpu", "--quiet"])
        runs["vectorize each frame"] = (pred, t)
        for name, extra in [("video", []), ("video --tracker unmoved", ["--tracker", "unmoved"])]:
            pred = os.path.join(out, f"c{c}", name.replace(" ", "_").replace("-", ""))
            os.makedirs(pred, exist_ok=True)
            t = run([a.bin, "video", src, "-o", os.path.join(pred, "clip.json"), "--frames", pred,
                     "--backend", "cpu", "--quiet"] + extra)
            runs[name] = (pred, t)
        base = runs["vectorize each frame"][1]
        for name, (pred, t) in runs.items():
            rows, ids = score(a.python, a.bench, pred, a.data)
            rows = [r for r in rows if f"_c{c}_" in r["name"] and r.get("cd_px")]
            cd = sum(float(r["cd_px"]) for r in rows) / len(rows)
            psnr = sum(float(r["psnr"]) for r in rows) / len(rows)
            idc, ipg = ids.get(c, (float("nan"), float("nan")))
            ratio = "" if name.startswith("vectorize") else f"{t / base:.2f}"
            print(f"| {c} | {name} | {cd:.3f} | {psnr:.2f} | {idc:.3f} | {ipg:.2f} | {t:.2f} | {ratio} |")
            sys.stdout.flush()


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Scan-resolution benchmark: the bench's drawings drawn again at k times their size.

For each drawing of a bench set (default: clean, the 512 px ones), the ground truth's points and widths
are scaled by k, written as SVG with the bench's `common.strokes_to_svg`, and rasterised by resvg
(`common.rasterize_svg`) at k times the size, as a higher-resolution scan of the same page would be.
linesplat vectorizes the 1x input (the bench's own PNG) and each k-times input; every run is scored with
the bench's `score.score_item` against the ground truth at its own scale, and the centerline Chamfer
distance is divided by k so that it reads in pixels of the 1x drawing.

Reported per scale: strokes (and their ratio to 1x), CD / k, PSNR through resvg, time and peak RSS of
the process (from GNU time's %M). Run it with the bench's venv, which has numpy, PIL and
resvg_py:

    /tmp/benchvenv/bin/python scripts/hires_bench.py --bin target/release/linesplat \
        --bench ../shared/bench --scales 1,4 --limit 8 --out /tmp/hires
"""

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import time


def scaled_gt(gt, k, page=None):
    """The ground truth with every coordinate and width multiplied by k, on a canvas k times
    the size (or `page`, (W, H), with the drawing at its top left)."""
    out = dict(gt)
    out["width"], out["height"] = page or (round(gt["width"] * k), round(gt["height"] * k))
    strokes = []
    for s in gt["strokes"]:
        t = dict(s)
        t["beziers"] = [[[x * k, y * k] for x, y in b] for b in s["beziers"]]
        t["width"] = s["width"] * k
        if s.get("width_poly"):
            t["width_poly"] = [c * k for c in s["width_poly"]]
        strokes.append(t)
    out["strokes"] = strokes
    if gt.get("total_length") is not None:
        out["total_length"] = gt["total_length"] * k
    return out


def run_timed(cmd, scratch):
    """Runs cmd; returns (rc, wall seconds, peak RSS in MB of that process, stderr tail).

    The peak RSS comes from GNU time, which forks the command from its own small process: a
    child forked from this Python process would count the pages it inherits (the rasterised
    inputs) in its peak."""
    rss_file = os.path.join(scratch, "rss.txt")
    timed = ["/usr/bin/time", "-f", "%M", "-o", rss_file] + cmd if os.path.exists("/usr/bin/time") else cmd
    t0 = time.perf_counter()
    p = subprocess.run(timed, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    wall = time.perf_counter() - t0
    rss = float("nan")
    if timed is not cmd:
        try:
            with open(rss_file) as f:
                rss = float(f.read().split()[-1]) / 1024.0
        except (OSError, ValueError, IndexError):
            pass
    return p.returncode, wall, rss, p.stderr.decode(errors="replace")[-400:]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bin", required=True, help="the linesplat binary")
    ap.add_argument("--bench", default="../shared/bench", help="the bench folder (common.py, score.py, data/)")
    ap.add_argument("--set", default="clean")
    ap.add_argument("--size", type=int, default=512, help="only drawings of this width (0: all)")
    ap.add_argument("--scales", default="1,4", help="comma list of scales (1: the bench's own input)")
    ap.add_argument("--page", default="", help="WxH canvas of the scaled drawings (default: k times the size)")
    ap.add_argument("--data", default="", help="the set's folder (default: BENCH/data/SET; gen_data.py --out makes others)")
    ap.add_argument("--limit", type=int, default=8, help="the first N drawings (0: all)")
    ap.add_argument("--out", required=True, help="folder for inputs, outputs and results.json")
    ap.add_argument("--extra", default="", help="extra arguments to `linesplat vectorize`, space separated")
    a = ap.parse_args(argv)

    sys.path.insert(0, os.path.abspath(a.bench))
    import common as C  # noqa: E402  (the bench's own module)
    import score as S  # noqa: E402

    data = a.data or os.path.join(a.bench, "data", a.set)
    page = tuple(int(v) for v in a.page.lower().split("x")) if a.page else None
    names = sorted(f[:-5] for f in os.listdir(data) if f.endswith(".json"))
    gts = []
    for n in names:
        gt = C.load_stroke_json(os.path.join(data, n + ".json"))
        if a.size and gt["width"] != a.size:
            continue
        gts.append((n, gt))
    if a.limit:
        gts = gts[: a.limit]
    scales = [float(s) for s in a.scales.split(",") if s.strip()]
    os.makedirs(a.out, exist_ok=True)
    rows = []
    for k in scales:
        gdir = os.path.join(a.out, f"gt{k:g}")
        pdir = os.path.join(a.out, f"pred{k:g}")
        os.makedirs(gdir, exist_ok=True)
        os.makedirs(pdir, exist_ok=True)
        for n, gt in gts:
            if k == 1:
                shutil.copy(os.path.join(data, n + ".png"), os.path.join(gdir, n + ".png"))
                g = gt
            else:
                g = scaled_gt(gt, k, page)
                svg = C.strokes_to_svg(g["strokes"], g["width"], g["height"])
                C.save_gray(os.path.join(gdir, n + ".png"), C.rasterize_svg(svg, g["width"], g["height"]))
            with open(os.path.join(gdir, n + ".json"), "w") as f:
                json.dump(g, f)
            cmd = [a.bin, "vectorize", "--quiet", os.path.join(gdir, n + ".png"),
                   "-o", os.path.join(pdir, n + ".svg"), "--json", os.path.join(pdir, n + ".json")]
            cmd += a.extra.split()
            rc, wall, rss, err = run_timed(cmd, a.out)
            row = S.score_item(os.path.join(gdir, n + ".json"), pdir, {n: {"time_s": wall, "rc": rc}})
            row.update(scale=k, rss_mb=rss, rc=rc)
            if rc != 0:
                row["stderr"] = err
            if row.get("cd_px") is not None:
                row["cd_px_1x"] = row["cd_px"] / k
            rows.append(row)
            print(f"{k:g}x {n}: rc {rc}, {row.get('n_strokes')} strokes (GT {row['n_strokes_gt']}), "
                  f"CD/k {row.get('cd_px_1x', float('nan')):.3f}, PSNR {row.get('psnr', float('nan')):.2f}, "
                  f"{wall:.2f} s, {rss:.0f} MB", flush=True)
    with open(os.path.join(a.out, "results.json"), "w") as f:
        json.dump(rows, f, indent=1)

    def mean(k, key):
        v = [r[key] for r in rows if r["scale"] == k and isinstance(r.get(key), (int, float))]
        return statistics.fmean(v) if v else float("nan")

    def median(k, key):
        v = [r[key] for r in rows if r["scale"] == k and isinstance(r.get(key), (int, float))]
        return statistics.median(v) if v else float("nan")

    base = scales[0]
    print()
    print(f"| scale | strokes (GT {mean(base, 'n_strokes_gt'):.1f}) | CD / scale [px] | PSNR [dB] "
          f"| time, median [s] | time / {base:g}x | peak RSS, max [MB] |")
    print("|---|---|---|---|---|---|---|")
    for k in scales:
        ratio = mean(k, "n_strokes") / mean(base, "n_strokes")
        rss = max((r["rss_mb"] for r in rows if r["scale"] == k), default=float("nan"))
        print(f"| {k:g}x | {mean(k, 'n_strokes'):.1f} ({ratio:.2f}x) | {mean(k, 'cd_px_1x'):.3f} "
              f"| {mean(k, 'psnr'):.2f} | {median(k, 'time_s'):.2f} "
              f"| {median(k, 'time_s') / median(base, 'time_s'):.2f}x | {rss:.0f} |")
    failed = [r for r in rows if r["rc"] != 0]
    if failed:
        print(f"{len(failed)} runs failed: " + ", ".join(f"{r['scale']:g}x {r['name']}" for r in failed))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

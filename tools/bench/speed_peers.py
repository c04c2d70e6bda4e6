#!/usr/bin/env python3
"""Speed against the peers, one run, one report: the merge command against
OpenCV's Debevec (whole processes, wall and CPU), the merge kernel against
MergeDebevec, and the bracket against its physical minimum.

Rows (each a ratio, the median of interleaved pairs so that both sides of a
pair see the same state of a shared machine):
- `lightprobe merge` of a six-stop 1280x960 capture to a PIZ EXR (the
  default), and to an uncompressed EXR, against one Python process that
  loads the PNGs with OpenCV, calibrates and merges with Debevec, and writes
  Radiance .hdr (its cheapest output);
- the merge kernel: lightprobe's in-cache fold (debug log) against
  `MergeDebevec.process`, both on decoded frames with a known response;
- `lightprobe bench bracket --realtime`: the measured-settle row's time over
  the physical minimum (the simulated webcam paced in real time).

    speed_peers.py --lightprobe BIN --out DIR [--runs 7]
    speed_peers.py opencv-merge LIST OUT.hdr     (the timed OpenCV process)

A benchmark, not a test: nothing asserts.
"""
import argparse
import json
import os
import re
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from stamp import stamp  # noqa: E402

HERE = Path(__file__).resolve().parent


def opencv_merge(list_path, out):
    import cv2
    import numpy as np

    t0 = time.perf_counter()
    frames = []
    for line in Path(list_path).read_text().splitlines():
        f = line.split("#")[0].split()
        if f:
            frames.append((str(Path(list_path).parent / f[0]), float(f[1])))
    images = [cv2.imread(p, cv2.IMREAD_COLOR) for p, _ in frames]
    times = np.array([t for _, t in frames], dtype=np.float32)
    t1 = time.perf_counter()
    response = cv2.createCalibrateDebevec().process(images, times)
    t2 = time.perf_counter()
    hdr = cv2.createMergeDebevec().process(images, times, response)
    t3 = time.perf_counter()
    cv2.imwrite(str(out), hdr)
    t4 = time.perf_counter()
    print(json.dumps({"load": t1 - t0, "calibrate": t2 - t1, "merge": t3 - t2, "write": t4 - t3,
                      "threads": cv2.getNumThreads(), "version": cv2.__version__}))


def run(cmd, env=None):
    """(wall s, CPU s of the process and its threads, stdout+stderr)."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, cmd))}: exit {p.returncode}: {p.stderr[-400:]}")
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return wall, cpu, p.stdout + p.stderr


def fold_seconds(log):
    log = re.sub(r"\x1b\[[0-9;]*m", "", log)
    m = re.search(r"in-cache merge fold=([0-9.]+)(ms|µs|s)\b", log)
    if not m:
        raise RuntimeError("no in-cache merge timing in lightprobe's debug log")
    return float(m.group(1)) * {"ms": 1e-3, "µs": 1e-6, "s": 1.0}[m.group(2)]


def capture(lp, out):
    cap = out / "capture"
    if not list(cap.glob("capture-*/manifest.json")):
        run([lp, "capture", "--config", HERE / "six-stops.toml", "--out", cap])
    d = sorted(p.parent for p in cap.glob("capture-*/manifest.json"))[0]
    m = json.loads((d / "manifest.json").read_text())
    stack = out / "stack.txt"
    stack.write_text("".join(f"{(d / f['file']).resolve()} {f['exposure_s'] * f['gain'] * f['nd_transmission']!r}\n"
                             for f in m["frames"]))
    return stack, m


def med(xs):
    return statistics.median(xs)


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "opencv-merge":
        return opencv_merge(sys.argv[2], sys.argv[3])
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--lightprobe", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--no-bracket", action="store_true", help="skip the real-time bracket (about a minute)")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    lp = a.lightprobe.resolve()
    stack, manifest = capture(lp, a.out)
    size = f"{manifest['camera']['width']}×{manifest['camera']['height']}"
    cv = [sys.executable, __file__, "opencv-merge", stack, a.out / "opencv.hdr"]
    piz, none = a.out / "lightprobe.exr", a.out / "lightprobe-none.exr"
    csv = a.out / "response.csv"
    run([lp, "response", "--list", stack, "--out", csv])
    debug = dict(os.environ, RUST_LOG="lightprobe=debug", NO_COLOR="1")
    rows = {k: [] for k in ("piz", "none", "cv", "fold", "cvmerge")}
    for _ in range(a.runs):
        rows["piz"].append(run([lp, "merge", "--list", stack, "--out", piz])[:2])
        w, c, out = run(cv)
        rows["cv"].append((w, c))
        rows["cvmerge"].append(json.loads(out.strip().splitlines()[-1])["merge"])
        rows["none"].append(run([lp, "merge", "--list", stack, "--out", none, "--compression", "none"])[:2])
        rows["fold"].append(fold_seconds(run([lp, "merge", "--list", stack, "--out", a.out / "k.hdr",
                                              "--response", csv], env=debug)[2]))
    pair = lambda key: med([c[0] / x[0] for x, c in zip(rows[key], rows["cv"])])  # noqa: E731
    cpu = lambda key: med([x[1] for x in rows[key]])  # noqa: E731
    wall = lambda key: med([x[0] for x in rows[key]])  # noqa: E731
    kernel = med([c / f for f, c in zip(rows["fold"], rows["cvmerge"])])
    md = [f"# Speed against the peers: {len(manifest['frames'])}-frame {size} bracket, {os.cpu_count()} cores, "
          f"median of {a.runs} interleaved pairs", "", stamp(), "",
          "| job | lightprobe wall | lightprobe CPU | peer | peer wall | peer CPU | ratio (peer / lightprobe, wall) |",
          "|---|---:|---:|---|---:|---:|---:|"]
    cvname = "OpenCV Debevec (Python: load, calibrate, merge, .hdr)"
    md.append(f"| merge to a file (`merge`, PIZ EXR, {piz.stat().st_size / 1e6:.1f} MB) | {wall('piz'):.3f} s | "
              f"{cpu('piz'):.3f} s | {cvname} | {wall('cv'):.3f} s | {cpu('cv'):.3f} s | **{pair('piz'):.2f}×** |")
    md.append(f"| the same, uncompressed EXR ({none.stat().st_size / 1e6:.1f} MB) | {wall('none'):.3f} s | "
              f"{cpu('none'):.3f} s | {cvname} | {wall('cv'):.3f} s | {cpu('cv'):.3f} s | {pair('none'):.2f}× |")
    md.append(f"| merge kernel (frames decoded, response known) | {med(rows['fold']) * 1e3:.1f} ms | | "
              f"`MergeDebevec.process` | {med(rows['cvmerge']) * 1e3:.1f} ms | | **{kernel:.1f}×** |")
    report = {"runs": a.runs, "size": size, "rows": rows, "ratios": {"merge_piz": pair("piz"),
              "merge_none": pair("none"), "kernel": kernel}}
    if not a.no_bracket:
        _, _, out = run([lp, "bench", "bracket", "--realtime", "--out", a.out / "bracket"])
        line = next((r for r in (a.out / "bracket" / "report.md").read_text().splitlines()
                     if re.match(r"\s*3 \|", r)), None)
        if line:
            f = [x.strip() for x in line.split("|")]
            md.append(f"| bracket, paper's stops, simulated webcam in real time (settle 3, measured) | {f[4]} s | | "
                      f"physical minimum | {f[1]} s | | **{f[5]}× the minimum** (camera {f[3]}×) |")
            report["bracket"] = {"physical_min_s": float(f[1]), "camera_s": float(f[2]), "wall_s": float(f[4]),
                                 "wall_over_min": float(f[5])}
    md += ["", "- Ratios are medians of per-pair ratios; the machine is shared, so compare ratios, not times.",
           "- CPU is user + sys of the whole process (all threads), from `getrusage(RUSAGE_CHILDREN)`."]
    (a.out / "report.md").write_text("\n".join(md) + "\n")
    (a.out / "report.json").write_text(json.dumps(report, indent=1))
    print("\n".join(md))


if __name__ == "__main__":
    main()

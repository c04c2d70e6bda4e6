#!/usr/bin/env python3
"""Diffuse irradiance against Filament's cmgen at every map size: time and
error side by side.

For each size (default 256x128 ... 4096x2048) a few of the shared 1024x512
lat-long maps (default: sunrise, a low sun; courtyard, no light above the
threshold; forest, several small lights) are resampled in numpy and written
as EXR under OUT/maps/: down by a solid-angle weighted box average (exactly
energy preserving), up by bilinear interpolation at texel centres (wrapping
in u, clamped in v; Σ L dω kept to ~1e-4, the report lists the ratio).

Per (map, size), three commands run in INTERLEAVED triples, --runs times,
after one untimed warm-up of each (file cache, page faults):
- `lightprobe prefilter MAP --glossy "" --out D`: the default diffuse model
  (the error-budget search: SH orders and lights, sizes 128..1024);
- `lightprobe prefilter MAP --order 2 --max-lights 0 --glossy "" --out D`:
  plain SH9, cmgen's model (no lights taken out, as tools/bench-illum);
- `cmgen -q --sh=3 --sh-irradiance --no-mirror --sh-output=F MAP` (its
  default --sh-window=auto and 256² cube, as illum_peers.py).
Times: wall (perf_counter) and CPU (getrusage(RUSAGE_CHILDREN) delta,
user + sys, all threads) of the whole CLI; medians over runs, and the
median of the per-triple ratios cmgen / lightprobe.

Error, once per (map, size), against lightprobe's brute-force
`diffuse_reference.exr` of that same input (E/pi on the 64x32 normals;
written by the warm-up run with --reference): nrmse as illum_peers.py
(solid-angle weighted, over the RMS of the reference), plus lightprobe's own
figures (RMS over the mean irradiance, worst direction floored at 10% of the
mean; src/illum/accuracy.rs). SH9 rows are scored from their 9 coefficients
(illum_peers' conventions and cmgen frame); the default model, which may
add lights back from their texels or filter directly, is scored through the
`diffuse.exr` it wrote, read bilinearly at the normals as the renderer (and
lightprobe's budget) reads it. A benchmark, not a test.

    diffuse_sizes.py --lightprobe BIN [--out target/bench-diffuse] [--runs 5]
        [--maps DIR] [--names sunrise,courtyard,forest] [--sizes 256,512,...]
"""
import argparse
import json
import math
import resource
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import OpenEXR

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import illum_peers as ip  # noqa: E402
from stamp import ROOT, stamp  # noqa: E402

SIZES = [256, 512, 1024, 2048, 4096]
GRID = (64, 32)


def row_weights(h):
    """Solid angle of one texel per row of a lat-long map h high, up to 2π/w."""
    t = np.arange(h + 1) / h * math.pi
    return np.cos(t[:-1]) - np.cos(t[1:])


def energy(img):
    h, w, _ = img.shape
    return (img * row_weights(h)[:, None, None]).sum((0, 1)) * 2 * math.pi / w


def resample(src, w):
    """src (h, w0, 3) to (w/2, w, 3): box (solid-angle weighted) down, bilinear up."""
    h0, w0, _ = src.shape
    h = w // 2
    if w == w0:
        return src.copy()
    if w < w0:
        f = w0 // w
        assert f * w == w0, "downsampling needs an integer factor"
        rw = row_weights(h0)[:, None, None]
        s = (src * rw).reshape(h, f, w, f, 3).sum((1, 3))
        return s / (rw.reshape(h, f, 1, 1).sum(1) * f)
    x = (np.arange(w) + 0.5) / w * w0 - 0.5
    y = np.clip((np.arange(h) + 0.5) / h * h0 - 0.5, 0, h0 - 1)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = (x - x0)[None, :, None], (y - y0)[:, None, None]
    xa, xb = x0 % w0, (x0 + 1) % w0
    ya, yb = y0, np.minimum(y0 + 1, h0 - 1)
    top = src[ya][:, xa] * (1 - fx) + src[ya][:, xb] * fx
    bot = src[yb][:, xa] * (1 - fx) + src[yb][:, xb] * fx
    return top * (1 - fy) + bot * fy


def write_exr(path, img):
    hdr = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(hdr, {"RGB": np.ascontiguousarray(img, dtype=np.float32)}).write(str(path))


def at_normals(img, w, h):
    """img (lat-long) read bilinearly at the texel centres of a w x h grid (src/envmap sample)."""
    H, W, _ = img.shape
    x = (np.arange(w) + 0.5) / w * W - 0.5
    y = np.clip((np.arange(h) + 0.5) / h * H - 0.5, 0, H - 1)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = (x - x0)[None, :, None], (y - y0)[:, None, None]
    xa, xb = x0 % W, (x0 + 1) % W
    ya, yb = y0, np.minimum(y0 + 1, H - 1)
    top = img[ya][:, xa] * (1 - fx) + img[ya][:, xb] * fx
    bot = img[yb][:, xa] * (1 - fx) + img[yb][:, xb] * fx
    return top * (1 - fy) + bot * fy


def scores(a, ref, dw):
    """nrmse (illum_peers), RMS over the mean and worst direction (src/illum/accuracy.rs)."""
    wt = dw[:, None, None]
    total = dw.sum() * ref.shape[1]
    mean = (wt * ref).sum((0, 1)) / total
    rms = math.sqrt(float((wt * (a - ref) ** 2).sum()) / (3 * total))
    worst = float((np.abs(a - ref) / np.maximum(0.1 * mean, ref)).max())
    return {"nrmse": ip.nrmse(a, ref, dw), "rms_over_mean": rms / float(mean.mean()), "worst": worst}


def run_timed(cmd, cwd=None):
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd)
    wall = time.perf_counter() - t
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, cmd))} failed:\n{p.stderr[-2000:]}")
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return wall, cpu


def bench_one(lp, cmgen, m, work, runs):
    # cmgen runs inside `work`: every path it is given must be absolute.
    m, work = m.resolve(), work.resolve()
    lp_dir, o2_dir = work / "lp_default", work / "lp_order2"
    txt = work / "cmgen_sh.txt"
    cmds = {
        "lp_default": [lp, "prefilter", str(m), "--glossy", "", "--out", str(lp_dir)],
        "lp_order2": [lp, "prefilter", str(m), "--order", "2", "--max-lights", "0", "--glossy", "",
                      "--out", str(o2_dir)],
        "cmgen": [cmgen, "-q", "--sh=3", "--sh-irradiance", "--no-mirror", f"--sh-output={txt}", str(m)],
    }
    # Warm-up (untimed); the SH9 one also writes the reference.
    run_timed(cmds["lp_default"])
    run_timed(cmds["lp_order2"] + ["--reference"])
    run_timed(cmds["cmgen"], cwd=work)
    t = {k: {"wall": [], "cpu": []} for k in cmds}
    for _ in range(runs):
        for k, c in cmds.items():
            w, u = run_timed(c, cwd=work if k == "cmgen" else None)
            t[k]["wall"].append(w)
            t[k]["cpu"].append(u)
    ref = ip.read_exr(o2_dir / "diffuse_reference.exr")
    d, dw = ip.latlong_normals(*GRID)
    out = {}
    sh = json.loads((lp_dir / "sh.json").read_text())
    e = scores(at_normals(ip.read_exr(lp_dir / "diffuse.exr"), *GRID), ref, dw)
    e["says_rms_over_mean"] = sh["error"]["rms_over_mean"]
    e["says_worst"] = sh["error"]["worst_direction"]
    out["lp_default"] = {"model": sh["model_description"],
                         "scored": "diffuse.exr, bilinear", **e}
    sh2 = json.loads((o2_dir / "sh.json").read_text())
    assert sh2["order"] == 2 and not sh2["lights_subtracted"]
    lc = np.array(sh2["coefficients"])
    e = scores(np.einsum("hwk,kc->hwc", ip.lp_basis(d), lc * ip.a_hat()[:, None]) / math.pi, ref, dw)
    e["says_rms_over_mean"] = sh2["error"]["rms_over_mean"]
    e["says_worst"] = sh2["error"]["worst_direction"]
    out["lp_order2"] = {"model": f"--max-lights 0: {sh2['model_description']}", "scored": "9 coefficients", **e}
    cc = ip.parse_cmgen(txt.read_text())
    s = np.einsum("ij,hwj->hwi", ip.CMGEN_FRAME, d)
    out["cmgen"] = {"model": "SH9 (--sh=3, window auto, 256² cube)", "scored": "9 coefficients",
                    **scores(np.einsum("hwk,kc->hwc", ip.cmgen_basis(s), cc) / math.pi, ref, dw)}
    for k in cmds:
        out[k].update(wall_s=statistics.median(t[k]["wall"]), cpu_s=statistics.median(t[k]["cpu"]),
                      walls=t[k]["wall"], cpus=t[k]["cpu"])
    for k in ("lp_default", "lp_order2"):
        out[k]["ratio_wall"] = statistics.median(c / l for c, l in zip(t["cmgen"]["wall"], t[k]["wall"]))
        out[k]["ratio_cpu"] = statistics.median(c / l for c, l in zip(t["cmgen"]["cpu"], t[k]["cpu"]))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lightprobe", required=True)
    ap.add_argument("--out", default=str(ROOT / "target/bench-diffuse"))
    ap.add_argument("--maps", default=str(ROOT / "tests/data/valid/envmaps"))
    ap.add_argument("--names", default="sunrise,courtyard,forest")
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)), help="map widths (height is half)")
    ap.add_argument("--runs", type=int, default=5)
    a = ap.parse_args()
    cmgen = shutil.which("cmgen")
    if not cmgen:
        sys.exit("diffuse_sizes.py: cmgen not on PATH (apt-get install libfilament-tools)")
    lp = str(Path(a.lightprobe).resolve())
    out = Path(a.out)
    (out / "maps").mkdir(parents=True, exist_ok=True)
    names = [n for n in a.names.split(",") if n]
    sizes = [int(s) for s in a.sizes.split(",") if s]
    results = []
    for n in names:
        src = ip.read_exr(Path(a.maps) / f"{n}.exr")
        for w in sizes:
            img = resample(src, w)
            path = out / "maps" / f"{n}_{w}x{w // 2}.exr"
            write_exr(path, img)
            work = out / "runs" / f"{n}_{w}"
            work.mkdir(parents=True, exist_ok=True)
            r = {"map": n, "width": w, "height": w // 2, "source": f"{src.shape[1]}x{src.shape[0]}",
                 "energy_ratio": (energy(img) / energy(src)).tolist(), "tools": bench_one(lp, cmgen, path, work, a.runs)}
            results.append(r)
            print(json.dumps({"map": n, "width": w, **{k: [v["wall_s"], v["cpu_s"], v["nrmse"]]
                                                       for k, v in r["tools"].items()}}), file=sys.stderr)
    pkg = subprocess.run(["dpkg-query", "-W", "-f=${Version}", "libfilament-tools"], capture_output=True, text=True)
    meta = {"stamp": stamp(), "lightprobe": lp, "cmgen": cmgen, "cmgen_version": pkg.stdout.strip(),
            "runs": a.runs, "names": names, "sizes": sizes}
    (out / "report.json").write_text(json.dumps({**meta, "results": results}, indent=2))
    md = ["# Diffuse irradiance by map size: lightprobe against cmgen", "", meta["stamp"], "",
          f"lightprobe `{lp}`; cmgen `{cmgen}` (libfilament-tools {meta['cmgen_version']}). Maps {', '.join(names)} "
          f"from {a.maps}, resampled (box down / bilinear up) to each size. Whole CLI, interleaved, "
          f"medians of {a.runs} runs after a warm-up; CPU = user + sys of all threads. Ratio = median of "
          "per-run cmgen / lightprobe (> 1: lightprobe faster). Error against lightprobe's brute force "
          "(64×32 normals): nrmse over the RMS of the reference (illum_peers.py), RMS over the mean and "
          "worst direction (lightprobe's budget figures; in brackets what its sh.json says).", ""]
    label = {"lp_default": "lightprobe default", "lp_order2": "lightprobe --order 2", "cmgen": "cmgen"}
    for w in sizes:
        md += [f"## {w}×{w // 2}", "",
               "map | tool | model | wall ms | CPU ms | nrmse | RMS/mean | worst dir. | cmgen/this wall | cmgen/this CPU",
               "---|---|---|---|---|---|---|---|---|---"]
        for r in (r for r in results if r["width"] == w):
            for k, v in r["tools"].items():
                own = f" ({v['says_rms_over_mean'] * 100:.3f}%)" if "says_rms_over_mean" in v else ""
                ownw = f" ({v['says_worst'] * 100:.2f}%)" if "says_worst" in v else ""
                ratio = (f"{v['ratio_wall']:.2f} | {v['ratio_cpu']:.2f}" if "ratio_wall" in v else "– | –")
                md.append(f"{r['map']} | {label[k]} | {v['model']} | {v['wall_s'] * 1e3:.0f} | {v['cpu_s'] * 1e3:.0f}"
                          f" | {v['nrmse'] * 100:.3f}% | {v['rms_over_mean'] * 100:.3f}%{own}"
                          f" | {v['worst'] * 100:.2f}%{ownw} | {ratio}")
        md.append("")
    md += ["Resampling energy check (Σ L dω resampled / source, RGB):", ""]
    md += [f"- {r['map']} {r['width']}×{r['height']}: " + ", ".join(f"{x:.6f}" for x in r["energy_ratio"])
           for r in results]
    (out / "report.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Side-by-side HDR benchmark: `lightprobe merge` against OpenCV's Debevec and
Robertson and against `luminance-hdr-cli`, on one simulated six-stop capture.

Every tool merges the same PNGs. Each output is compared with the simulator's
`truth.exr` after one global scale per channel (the median truth/estimate ratio
over the evaluated pixels), on one pixel set: inside the ball (0.95 r) and not
flagged by lightprobe (clipped or dark in every frame). The sun (pixels that
lightprobe flags as clipped in every frame) is reported separately. Two floors
from the capture's `truth.json` say what the frames allow: the best linear
unbiased merge (noise model) and the photon-noise Cramér–Rao bound. Times are
wall clock, the median of --runs runs. A benchmark, not a test: nothing asserts.

    hdr_peers.py --capture DIR --lightprobe BIN --out DIR [--runs 3]
    hdr_peers.py opencv-merge {debevec,robertson} LIST OUT.exr   (the timed OpenCV command)
"""
import argparse
import json
import math
import re
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import OpenEXR

sys.path.insert(0, str(Path(__file__).resolve().parent))
from stamp import stamp  # noqa: E402

LP_FULL = "merge (CLI: load + recover + merge + EXR)"
LP_RESP = "response (CLI: load + recover + CSV/plot)"
LP_HDR = "merge --response to .hdr (CLI: load + merge + RGBE)"
LP_FOLD = "in-process merge (frames decoded; fold + output allocation)"


def read_exr(path):
    """RGB as float64 (H, W, 3), and the `flags` channel if there is one."""
    ch = OpenEXR.File(str(path)).channels()
    rgb = ch["RGB"].pixels if "RGB" in ch else np.stack([ch[c].pixels for c in "RGB"], -1)
    flags = ch["flags"].pixels.astype(np.int64) if "flags" in ch else None
    return rgb.astype(np.float64), flags


def write_exr(path, rgb):
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, {"RGB": np.ascontiguousarray(rgb, dtype=np.float32)}).write(str(path))


def read_list(path):
    """An exposure list, `PATH SECONDS` per line, paths relative to the list."""
    frames = []
    for line in Path(path).read_text().splitlines():
        line = line.split("#")[0].split()
        if line:
            frames.append((str(Path(path).parent / line[0]), float(line[1])))
    return frames


def opencv_merge(method, list_path, out):
    """The OpenCV peer as one command: load PNGs, recover the response, merge, write EXR."""
    import cv2

    t0 = time.perf_counter()
    frames = read_list(list_path)
    images = [cv2.imread(p, cv2.IMREAD_COLOR) for p in [f for f, _ in frames]]
    times = np.array([t for _, t in frames], dtype=np.float32)
    t1 = time.perf_counter()
    if method == "debevec":
        response = cv2.createCalibrateDebevec().process(images, times)
        t2 = time.perf_counter()
        hdr = cv2.createMergeDebevec().process(images, times, response)
    else:
        response = cv2.createCalibrateRobertson().process(images, times)
        t2 = time.perf_counter()
        hdr = cv2.createMergeRobertson().process(images, times, response)
    t3 = time.perf_counter()
    write_exr(out, hdr[..., ::-1])  # OpenCV is BGR
    t4 = time.perf_counter()
    print(json.dumps({"load": t1 - t0, "calibrate": t2 - t1, "merge": t3 - t2, "write": t4 - t3,
                      "threads": cv2.getNumThreads(), "version": cv2.__version__}))


def timed(cmd, runs, env=None):
    """Median wall time of `runs` runs of cmd; the last run's stdout."""
    walls, out = [], ""
    for _ in range(runs):
        t0 = time.perf_counter()
        p = subprocess.run(cmd, capture_output=True, text=True, env=env)
        walls.append(time.perf_counter() - t0)
        if p.returncode != 0:
            raise RuntimeError(f"{' '.join(map(str, cmd))}: exit {p.returncode}: "
                               f"{(p.stderr or p.stdout).strip().splitlines()[-1:]}")
        out = p.stdout
    return float(np.median(walls)), walls, out


def run_lightprobe(lp, stack, out, runs):
    exr, csv = out / "lightprobe.exr", out / "lightprobe-response.csv"
    rows = []
    t, w, _ = timed([lp, "response", "--list", stack, "--out", csv], runs)
    rows.append(("lightprobe", LP_RESP, t, w))
    t_given, w, _ = timed([lp, "merge", "--list", stack, "--out", exr, "--response", csv], runs)
    rows.append(("lightprobe", "merge --response (CLI: load + merge + EXR)", t_given, w))
    t_hdr, w, _ = timed([lp, "merge", "--list", stack, "--out", out / "lightprobe.hdr", "--response", csv], runs)
    rows.append(("lightprobe", LP_HDR, t_hdr, w))
    rows.append(("lightprobe", LP_FOLD, *in_process_merge(lp, stack, out, csv, runs)))
    t_full, w, _ = timed([lp, "merge", "--list", stack, "--out", exr], runs)
    rows.append(("lightprobe", LP_FULL, t_full, w))
    rows.append(("lightprobe", "EXR write (merge --response: EXR − .hdr; RGB + variance + valid + flags)",
                 t_given - t_hdr, []))
    return rows, {"lightprobe merge": exr}


def in_process_merge(lp, stack, out, csv, runs, at_least=5):
    """Median of the merge step alone (frames decoded, tables built: the fold
    over frames plus the output allocation), from lightprobe's debug log —
    the step OpenCV's `MergeDebevec.process` does."""
    env = dict(os.environ, RUST_LOG="lightprobe=debug", NO_COLOR="1")
    folds = []
    for _ in range(max(runs, at_least)):
        p = subprocess.run([lp, "merge", "--list", stack, "--out", out / "lightprobe.hdr", "--response", csv],
                           capture_output=True, text=True, env=env)
        log = re.sub(r"\x1b\[[0-9;]*m", "", p.stderr + p.stdout)
        for line in (l for l in log.splitlines() if "in-cache merge" in l):
            t = re.search(r"fold=([0-9.]+)(ms|µs|s)\b", line)
            if t:
                folds.append(float(t.group(1)) * {"ms": 1e-3, "µs": 1e-6, "s": 1.0}[t.group(2)])
    if not folds:
        raise RuntimeError("lightprobe printed no in-cache merge timing (RUST_LOG=lightprobe=debug)")
    return float(np.median(folds)), folds


def paired_merge(lp, stack, out, runs):
    """The merge-throughput ratio from interleaved runs: lightprobe's in-process
    merge, then OpenCV's in-process MergeDebevec, `runs` times, so that each pair
    sees the same state of the (shared, drifting) machine. Returns the median of
    the per-pair ratios, the ratios, and the pairs (seconds)."""
    csv = out / "lightprobe-response.csv"
    pairs = []
    for _ in range(runs):
        fold = in_process_merge(lp, stack, out, csv, 1, at_least=1)[0]
        _, _, stdout = timed([sys.executable, __file__, "opencv-merge", "debevec", stack, out / "opencv-debevec.exr"], 1)
        pairs.append((fold, json.loads(stdout.strip().splitlines()[-1])["merge"]))
    ratios = [cv / fold for fold, cv in pairs]
    return float(np.median(ratios)), ratios, pairs


def run_opencv(stack, out, runs):
    rows, outputs = [], {}
    for method in ("debevec", "robertson"):
        exr = out / f"opencv-{method}.exr"
        cmd = [sys.executable, __file__, "opencv-merge", method, stack, exr]
        n = runs if method == "debevec" else 1  # Robertson's calibration takes seconds
        inners, walls = [], []
        for _ in range(n):  # per-step medians over the runs, like the wall time
            t, w, stdout = timed(cmd, 1)
            walls += w
            inners.append(json.loads(stdout.strip().splitlines()[-1]))
        t, w = float(np.median(walls)), walls
        inner = dict(inners[-1])
        for step in ("load", "calibrate", "merge", "write"):
            inner[step] = float(np.median([i[step] for i in inners]))
        name = f"OpenCV {inner['version']} {method.capitalize()}"
        rows.append((name, f"full command (python + load + calibrate + merge + EXR), {inner['threads']} threads", t, w))
        for step in ("load", "calibrate", "merge", "write"):
            rows.append((name, f"in-process {step}", inner[step], []))
        outputs[name] = exr
    return rows, outputs


def run_luminance(frames, out, runs):
    """luminance-hdr-cli reads no PNG here ("cannot find the correct handler"), so the
    same pixels go in as 8-bit TIFF, converted once, untimed. -e takes EV = log2(t)."""
    exe = shutil.which("luminance-hdr-cli")
    if not exe:
        return [], {}, "luminance-hdr-cli not found (apt-get install luminance-hdr)"
    import cv2

    tif_dir = out / "tiff"
    tif_dir.mkdir(exist_ok=True)
    tifs = []
    for path, _ in frames:
        tif = tif_dir / (Path(path).stem + ".tif")
        cv2.imwrite(str(tif), cv2.imread(path, cv2.IMREAD_UNCHANGED))
        tifs.append(tif)
    ev = ",".join(f"{math.log2(t):.6f}" for _, t in frames)
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen")
    rows, outputs = [], {}
    variants = {"debevec, sRGB curve given": ["--hdrModel", "debevec", "--hdrResponseCurve", "srgb"],
                "robertsonauto (recovers the curve)": ["--hdrModel", "robertsonauto"]}
    try:
        for label, opts in variants.items():
            exr = out / f"luminance-{opts[1]}.exr"
            cmd = [exe, "-e", ev, "--hdrWeight", "triangular", *opts, "-s", exr, *tifs]
            t, w, _ = timed(cmd, runs, env)
            name = f"Luminance HDR ({label})"
            rows.append((name, "full command (load TIFF + merge + EXR)", t, w))
            outputs[name] = exr
    except RuntimeError as e:
        return rows, outputs, str(e)
    return rows, outputs, None


def channel_scales(est, truth, good, balanced):
    """Per-channel truth/estimate scale: the median ratio over `good`, or (balanced)
    the geometric mean of the per-decade median ratios, so that no one flat region
    (the simulated ground is half of the ball) sets the scale alone."""
    scales = []
    for c in range(3):
        t = truth[..., c][good]
        ratio = t / est[..., c][good]
        if balanced:
            dec = np.floor(np.log10(t))
            scales.append(float(np.exp(np.mean([np.log(np.median(ratio[dec == d])) for d in np.unique(dec)]))))
        else:
            scales.append(float(np.median(ratio)))
    return scales


def rel_errors(est, truth, mask, scale):
    """|scaled estimate − truth| / truth over mask, all channels; inf where the estimate is unusable."""
    rel, tv = [], []
    for c in range(3):
        e, t = est[..., c][mask] * scale[c], truth[..., c][mask]
        rel.append(np.where(np.isfinite(e) & (e > 0), np.abs(e - t) / np.maximum(t, 1e-30), np.inf))
        tv.append(t)
    return np.concatenate(rel), np.concatenate(tv)


def decade_medians(e, dec):
    """Count and median of errors `e` per decade `dec` of true radiance, keyed "1eD"."""
    return {f"1e{d}": {"n": int((dec == d).sum()), "median": float(np.median(e[dec == d]))} for d in np.unique(dec)}


def evaluate(est, truth, mask, sun):
    """Errors after one global scale per channel, over `mask`; the sun over `sun`."""
    bad = ~np.all(np.isfinite(est) & (est > 0), axis=-1)
    res = {"bad_pixels_eval": int((bad & mask).sum()), "bad_pixels_image": int(bad.sum()),
           "zero_pixels_image": int(np.any(est == 0, axis=-1).sum()),
           "nonfinite_pixels_image": int(np.any(~np.isfinite(est), axis=-1).sum())}
    good = mask & ~bad
    scale = channel_scales(est, truth, good, balanced=False)
    rel, tv = rel_errors(est, truth, mask, scale)
    dec = np.floor(np.log10(tv)).astype(int)
    res["rel"] = rel
    res.update(scale=scale, median=float(np.median(rel)), p95=float(np.percentile(rel, 95)), mean=float(np.mean(rel)),
               decades=decade_medians(rel, dec))
    scale_b = channel_scales(est, truth, good, balanced=True)
    rel_b, _ = rel_errors(est, truth, mask, scale_b)
    res["balanced"] = {"scale": scale_b, "median": float(np.median(rel_b)), "p95": float(np.percentile(rel_b, 95))}
    se = np.concatenate([est[..., c][sun] * scale[c] for c in range(3)])
    st = np.concatenate([truth[..., c][sun] for c in range(3)])
    ok = np.isfinite(se)
    res["sun"] = {"pixels": int(sun.sum()), "nonfinite": int((~ok).sum()),
                  "median_ratio": float(np.median(se[ok] / st[ok])) if ok.any() else None,
                  "energy_ratio": float(se[ok].sum() / st[ok].sum()) if ok.any() else None,
                  "peak_ratio": float(se[ok].max() / st.max()) if ok.any() else None}
    return res


def response_curve(spec):
    """The simulator's tone curve f and its inverse on [0, 1] (`ResponseCurve` in src/camera/sim/sensor.rs)."""
    kind = spec["kind"]
    if kind == "linear":
        fwd, inv = (lambda x: x), (lambda y: y)
    elif kind == "gamma":
        g = spec["gamma"]
        fwd, inv = (lambda x: x ** (1 / g)), (lambda y: y ** g)
    elif kind == "film":
        g, a = spec["gamma"], spec["shoulder"]
        fwd, inv = (lambda x: (1 + a) * x ** (1 / g) / (x ** (1 / g) + a)), (lambda y: (a * y / (1 + a - y)) ** g)
    else:
        fwd = lambda x: np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)
        inv = lambda y: np.where(y <= 0.040449936, y / 12.92, ((y + 0.055) / 1.055) ** 2.4)
    return (lambda x: fwd(np.clip(x, 0, 1))), (lambda y: inv(np.clip(y, 0, 1)))


def floors(truth_json, truth, mask):
    """Per evaluated pixel and channel (the order of rel_errors), the relative standard
    deviation of two floors, from the capture's truth.json (the same formulas as
    `SensorParams::photon_noise_floor` and `noise_model_floor`):
    - photon: 1/sqrt(photo-electrons over the frames that do not clip), the Cramér–Rao
      bound of any unbiased estimate from these frames;
    - model: the best linear unbiased merge (true curve, oracle weights from shot + read
      + ADC and output quantisation noise at the true radiance).
    None when the simulator had flicker or vignetting (the floors assume neither)."""
    t = json.loads(Path(truth_json).read_text())
    sn = t["sensor"]
    if sn.get("vignetting", 0) != 0 or any(f["flicker"] != 1.0 for f in t["frames"]):
        return None
    fwd, inv = response_curve(sn["response"])
    aperture = (2.4 / sn["f_number"]) ** 2
    codes, adc = 2 ** sn["output_bits"] - 1, 2 ** sn["adc_bits"] - 1
    out = {"photon": [], "model": []}
    for c in range(3):
        l = truth[..., c][mask]
        electrons, info = np.zeros_like(l), np.zeros_like(l)
        for f in t["frames"]:
            k = f["exposure_s"] * f["transmission"] * sn["sensitivity_e"][c] * aperture
            lam, full = l * k, 0.98 * sn["full_well_e"] / f["gain"]
            ok = lam < full
            z = fwd(lam / full) * codes
            d_out = (inv(np.minimum(z + 0.5, codes) / codes) - inv(np.maximum(z - 0.5, 0) / codes)) * full
            var = lam + sn["read_noise_e"] ** 2 + ((full / adc) ** 2 + d_out ** 2) / 12
            electrons += np.where(ok, lam, 0)
            info += np.where(ok, k * k / var, 0)
        out["photon"].append(1 / np.sqrt(np.maximum(electrons, 1e-300)))
        out["model"].append(1 / (np.sqrt(np.maximum(info, 1e-300)) * l))
    return {k: np.concatenate(v) for k, v in out.items()}


def floor_rows(fl, truth, mask):
    """The error an estimator at each floor would have: |N(0, 1)| × s per pixel (seeded draws),
    summarised like a tool's error, and the per-decade medians."""
    tv = np.concatenate([truth[..., c][mask] for c in range(3)])
    dec = np.floor(np.log10(tv)).astype(int)
    z = np.abs(np.random.default_rng(1).standard_normal(tv.size))
    rows = {}
    for name, s in fl.items():
        e = z * s
        rows[name] = {"median": float(np.median(e)), "p95": float(np.percentile(e, 95)), "mean": float(np.mean(e)),
                      "decades": decade_medians(e, dec)}
    return rows


def over_half_normal(r):
    """(median, p95) of |error| / σ ratios over |N(0, 1)|'s (0.6745, 1.960): 1 where the
    errors are exactly as large as σ says."""
    r = r[np.isfinite(r)]
    return float(np.median(r) / 0.6745), float(np.percentile(r, 95) / 1.960)


def efficiency(rel, s):
    """(median, p95) of err / floor, 1 when the floor is reached; below 1 is possible only
    for an estimate biased towards the scene (a curve or filter that has learnt its flat
    patches)."""
    return over_half_normal(rel / s)


def derived_notes(timings):
    """Figures the table cannot show directly: merge-only against OpenCV's in-process merge."""
    t = {(a, b): s for a, b, s, _ in timings}
    lp = {b: s for (a, b), s in t.items() if a == "lightprobe"}
    notes = []
    for (tool, step), s in t.items():
        if tool.startswith("OpenCV") and step == "in-process merge" and LP_FOLD in lp:
            notes.append(f"{tool}: in-process merge {fmt_ms(s)} ms against lightprobe's {fmt_ms(lp[LP_FOLD])} ms: "
                         f"merge throughput {s / lp[LP_FOLD]:.1f}× OpenCV's (median of runs).")
        if tool.startswith("OpenCV") and step == "in-process merge":
            load = t[(tool, "in-process load")]
            notes.append(f"{tool}: in-process load + merge = {fmt_ms(load + s)} ms against lightprobe "
                         f"`merge --response` to .hdr (process + load + merge + write) {fmt_ms(lp[LP_HDR])} ms: "
                         f"OpenCV/lightprobe = {(load + s) / lp[LP_HDR]:.2f}×.")
    return notes


def fmt_ms(s):
    return f"{s * 1000:.0f}" if s >= 0.1 else f"{s * 1000:.1f}"


def report(timings, errors, notes, meta, floor_summary=None):
    ref = {r[1]: r[2] for r in timings if r[0] == "lightprobe"}
    md = [f"# HDR peers: {meta['frames']} frames {meta['size']}, {meta['cores']} cores, median of {meta['runs']} runs",
          "", stamp(), "", "| tool | step | time (ms) | peer / lightprobe |", "|---|---|---:|---:|"]
    for tool, step, t, _ in timings:
        ratio = ""
        if tool != "lightprobe" and "calibrate" in step and "full" not in step:
            ratio = f"{t / ref[LP_RESP]:.2f}× response"
        elif tool != "lightprobe" and "full" in step:
            ratio = f"{t / ref[LP_FULL]:.2f}× merge"
        md.append(f"| {tool} | {step} | {fmt_ms(t)} | {ratio} |")
    decades = sorted({d for e in errors.values() for d in e["decades"]}, key=lambda d: int(d[2:]))
    md += ["", f"Relative error vs truth on {meta['eval_pixels']} ball pixels × 3 channels (inside 0.95 r, not flagged "
           "by lightprobe), after one scale per channel: the median truth/estimate ratio (the decade columns and the "
           "sun use it), or the decade-balanced one (geometric mean of per-decade median ratios). "
           f"Sun: {meta['sun_pixels']} pixels that lightprobe flags clipped in every frame (truth peak {meta['sun_peak']:.0f}; "
           "ratio = scaled estimate / truth; lightprobe's is a lower bound).", "",
           "| tool | median rel. err | p95 | mean | median, balanced scale | p95, balanced | "
           + " | ".join(f"median @ {d}" for d in decades)
           + " | sun median ratio | sun energy ratio | bad px (image) | error / noise-model floor (median, p95) |",
           "|---|---:|---:|---:|---:|---:|" + "---:|" * len(decades) + "---:|---:|---:|---:|"]
    for name, e in errors.items():
        dcol = " | ".join(f"{e['decades'][d]['median']:.4f}" if d in e["decades"] else "" for d in decades)
        sun = e["sun"]
        sr = lambda v: "n/a" if v is None else f"{v:.3g}"
        md.append(f"| {name} | {e['median']:.4f} | {e['p95']:.4f} | {e['mean']:.4f} | {e['balanced']['median']:.4f} | "
                  f"{e['balanced']['p95']:.4f} | {dcol} | {sr(sun['median_ratio'])} | "
                  f"{sr(sun['energy_ratio'])} | {e['bad_pixels_image']} ({e['zero_pixels_image']} zero, "
                  f"{e['nonfinite_pixels_image']} non-finite) | "
                  + (f"{e['efficiency']['model'][0]:.2f}, {e['efficiency']['model'][1]:.2f} |" if "efficiency" in e else "|"))
    for name, f in (floor_summary or {}).items():
        label = {"model": "floor: noise model (best linear unbiased merge, true curve)",
                 "photon": "floor: photon noise (Cramér–Rao, any unbiased estimate)"}[name]
        dcol = " | ".join(f"{f['decades'][d]['median']:.4f}" if d in f["decades"] else "" for d in decades)
        md.append(f"| {label} | {f['median']:.4f} | {f['p95']:.4f} | {f['mean']:.4f} | | | {dcol} | | | | |")
    md += [""] + [f"- {n}" for n in notes]
    return "\n".join(md) + "\n"


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "opencv-merge":
        return opencv_merge(*sys.argv[2:5])
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--capture", type=Path, required=True, help="a capture folder (manifest.json, truth.exr)")
    ap.add_argument("--lightprobe", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    manifest = json.loads((args.capture / "manifest.json").read_text())
    frames = [(str((args.capture / f["file"]).resolve()),
               f["exposure_s"] * f["gain"] * f["nd_transmission"]) for f in manifest["frames"]]
    stack = args.out / "stack.txt"
    stack.write_text("".join(f"{p} {t!r}\n" for p, t in frames))

    notes = []
    timings, outputs = run_lightprobe(args.lightprobe, stack, args.out, args.runs)
    rows, outs = run_opencv(stack, args.out, args.runs)
    timings += rows
    outputs.update(outs)
    paired = dict(zip(("median_ratio", "ratios", "pairs_s"), paired_merge(args.lightprobe, stack, args.out, args.runs)))
    notes.append(f"Interleaved merge runs (lightprobe, then OpenCV MergeDebevec, {args.runs} pairs): ratio "
                 f"median {paired['median_ratio']:.1f}×, per pair "
                 + ", ".join(f"{r:.1f}" for r in paired["ratios"]) + ".")
    rows, outs, why = run_luminance(frames, args.out, args.runs)
    timings += rows
    outputs.update(outs)
    if why:
        notes.append(f"Luminance HDR not measured: {why}")

    truth, _ = read_exr(args.capture / "truth.exr")
    lp, flags = read_exr(outputs["lightprobe merge"])
    cx, cy, r = manifest["probe"]["ball_circle"]
    yy, xx = np.mgrid[: truth.shape[0], : truth.shape[1]]
    d2 = (xx - cx) ** 2 + (yy - cy) ** 2
    mask = (d2 < (0.95 * r) ** 2) & (flags & 3 == 0) & np.all(truth > 0, axis=-1)
    sun = (d2 < r * r) & (flags & 1 != 0)
    errors = {name: evaluate(read_exr(p)[0], truth, mask, sun) for name, p in outputs.items()}
    fl = floors(args.capture / "truth.json", truth, mask) if (args.capture / "truth.json").exists() else None
    floor_summary = None
    if fl is None:
        notes.append("No floors: the capture has no truth.json, or the simulator had flicker or vignetting.")
    else:
        floor_summary = floor_rows(fl, truth, mask)
        for name, e in errors.items():
            e["efficiency"] = {k: efficiency(e["rel"], v) for k, v in fl.items()}
        lp_eff = errors["lightprobe merge"]["efficiency"]
        notes.append(f"Floors (what an estimator that reaches them would score, from truth.json): noise model "
                     f"(best linear unbiased merge) {floor_summary['model']['median']:.4f} / "
                     f"{floor_summary['model']['p95']:.4f}, photon noise (Cramér–Rao) "
                     f"{floor_summary['photon']['median']:.4f} / {floor_summary['photon']['p95']:.4f}. lightprobe's "
                     f"error over the noise-model floor: median {lp_eff['model'][0]:.3f}, p95 {lp_eff['model'][1]:.3f}.")
        for name, e in errors.items():
            if e["median"] < floor_summary["photon"]["median"]:
                notes.append(f"{name}: median {e['median']:.4f} is below the photon-noise floor's "
                             f"{floor_summary['photon']['median']:.4f}, which no unbiased per-pixel estimate can "
                             f"reach: its output is biased towards this scene (error over the floor by decade: "
                             + ", ".join(f"{d} {e['decades'][d]['median'] / floor_summary['photon']['decades'][d]['median']:.2f}"
                                         for d in e["decades"] if d in floor_summary["photon"]["decades"]) + ").")
    for e in errors.values():
        del e["rel"]
    ch = OpenEXR.File(str(outputs["lightprobe merge"])).channels()
    if "variance" in ch:
        # The variance channel as an error bar: |scaled estimate − truth| / scaled σ is |N(0, 1)| if honest.
        var, scale = ch["variance"].pixels.astype(np.float64), errors["lightprobe merge"]["scale"]
        z = np.concatenate([np.abs(lp[..., c][mask] * scale[c] - truth[..., c][mask])
                            / (np.sqrt(var[..., c][mask]) * scale[c]) for c in range(3)])
        sigma = dict(zip(("median", "p95"), over_half_normal(z)))
        errors["lightprobe merge"]["sigma_calibration"] = sigma
        notes.append(f"lightprobe's variance channel as an error bar: |error| / σ over |N(0, 1)|'s, median "
                     f"{sigma['median']:.3f}, p95 {sigma['p95']:.3f} (1 = σ is honest; above 1, σ understates).")
    notes.append(f"lightprobe flags over the whole image: {int((flags & 1 != 0).sum())} clipped, "
                 f"{int((flags & 2 != 0).sum())} dark in every frame.")
    meta = {"frames": len(frames), "size": f"{truth.shape[1]}×{truth.shape[0]}", "cores": os.cpu_count(),
            "runs": args.runs, "eval_pixels": int(mask.sum()), "sun_pixels": int(sun.sum()),
            "sun_peak": float(truth[sun].max()) if sun.any() else float("nan"),
            "exposures_s": [t for _, t in frames], "capture": str(args.capture)}
    notes += derived_notes(timings)
    md = report(timings, errors, notes, meta, floor_summary)
    (args.out / "report.md").write_text(md)
    (args.out / "report.json").write_text(json.dumps(
        {"meta": meta, "notes": notes, "errors": errors, "floors": floor_summary, "paired_merge": paired,
         "timings": [{"tool": a, "step": b, "median_s": t, "runs_s": w} for a, b, t, w in timings]}, indent=1))
    print(md)


if __name__ == "__main__":
    main()

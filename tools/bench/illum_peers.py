#!/usr/bin/env python3
"""Side-by-side SH9 irradiance benchmark: `lightprobe prefilter --order 2`
against Filament's `cmgen --sh=3 --sh-irradiance`, on the shared lat-long maps.

Both tools' irradiance E(n) is evaluated on the 64x32 lat-long grid of
normals (DESIGN.md's convention) and compared, as E/pi, with lightprobe's
brute-force `diffuse_reference.exr` (solid-angle weighted nrmse over all
channels, as src/illum/reference.rs). Times are wall clock of the whole CLI
(decode + work + write), the median of --runs runs. A benchmark, not a test.

cmgen conventions (Filament 1.9.25, checked on the installed binary):
- `--sh=3 --sh-irradiance` prints (and `--sh-output=F.txt` writes) 9 lines
  `( r, g, b); // Llm, irradiance` in the order l=0; l=1 m=-1,0,1; l=2
  m=-2..2. They are E_lm = A_l * L_lm with A_0 = pi, A_1 = 2pi/3,
  A_2 = pi/4 (measured: the ratio to the `--sh=3` radiance coefficients with
  `--sh-window=no` is exactly pi, 2.0944, 0.7854), with no 1/pi and not
  pre-scaled by the basis constants (that is `--sh-shader`).
- The default `--sh-window=auto` windows the coefficients (to reduce
  ringing) differently for radiance and irradiance; we run both the default
  and `--sh-window=no`.
- Basis: real orthonormal SH with the Condon-Shortley phase, polar axis
  z of the cube-map direction s: Y_1-1 = -k1 s.y, Y_10 = k1 s.z,
  Y_11 = -k1 s.x, Y_2-2 = k s.x s.y, Y_2-1 = -k s.y s.z,
  Y_20 = k20 (3 s.z^2 - 1), Y_21 = -k s.z s.x, Y_22 = k22 (s.x^2 - s.y^2).
- Frame: cmgen's equirect -> cube conversion puts the map centre at +Z
  (ours: -Z) with +Y up and u growing towards +X in both, so with
  `--no-mirror` the cube direction is s = CMGEN_FRAME @ d = (x, y, -z) of
  our world direction d (a reflection). Verified per map: of all 48 signed
  axis permutations, this one gives cmgen's 9 coefficients the lowest nrmse
  against the reference ("best of 48 frames is ours"); the band-1 moment
  direction agrees with lightprobe's (cos); and a control without the z
  flip (s = d) is far worse.
- Band 0 checks the scaling: E_00 / (pi L_00) should be 1 (cmgen's
  E_00 = pi L_00); where it is not (a small bright sun), it is cmgen's
  equirect -> cube resampling at `--size` (default 256) losing energy,
  which the `--size=1024` run shows converging.
- "time ratio" is cmgen (default flags) over lightprobe, both whole CLIs.

    illum_peers.py --maps DIR --lightprobe BIN --out DIR [--runs 3]
"""
import argparse
import itertools
import json
import math
import re
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import OpenEXR

sys.path.insert(0, str(Path(__file__).resolve().parent))
from stamp import stamp  # noqa: E402

K0 = 0.5 / math.sqrt(math.pi)
K1 = math.sqrt(3.0 / (4.0 * math.pi))
K2 = math.sqrt(15.0 / (4.0 * math.pi))
K20 = math.sqrt(5.0 / (16.0 * math.pi))
K22 = math.sqrt(15.0 / (16.0 * math.pi))

# s = CMGEN_FRAME @ d (rows: s.x, s.y, s.z in our world x, y, z). Filled in
# from the fit on the shared maps (see main()); verified per map.
CMGEN_FRAME = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])


def read_exr(path):
    ch = OpenEXR.File(str(path)).channels()
    rgb = ch["RGB"].pixels if "RGB" in ch else np.stack([ch[c].pixels for c in "RGB"], -1)
    return rgb.astype(np.float64)


def latlong_normals(w, h):
    """Texel-centre directions (h, w, 3) and row solid angles (h,), DESIGN.md's lat-long."""
    u = (np.arange(w) + 0.5) / w
    v = (np.arange(h) + 0.5) / h
    phi = (u - 0.5) * 2 * math.pi
    theta = v * math.pi
    st = np.sin(theta)[:, None]
    d = np.stack([st * np.sin(phi)[None, :], np.cos(theta)[:, None] * np.ones((1, w)),
                  -st * np.cos(phi)[None, :]], -1)
    t0 = np.arange(h) / h * math.pi
    t1 = (np.arange(h) + 1) / h * math.pi
    dw = 2 * math.pi / w * (np.cos(t0) - np.cos(t1))
    return d, dw


def nrmse(a, r, dw):
    wt = dw[:, None, None]
    return math.sqrt(float((wt * (a - r) ** 2).sum()) / max(float((wt * r * r).sum()), 1e-300))


def lp_basis(d):
    """lightprobe's basis (src/illum/sh.rs): Sloan's z-polar real SH, no
    Condon-Shortley phase, at (xs, ys, zs) = (z, x, y) of the world direction."""
    xs, ys, zs = d[..., 2], d[..., 0], d[..., 1]
    return np.stack([np.full_like(xs, K0), K1 * ys, K1 * zs, K1 * xs, K2 * xs * ys, K2 * ys * zs,
                     K20 * (3 * zs * zs - 1), K2 * xs * zs, K22 * (xs * xs - ys * ys)], -1)


def cmgen_basis(s):
    """Filament's basis (CubemapSH::computeShBasis): z-polar, Condon-Shortley phase."""
    x, y, z = s[..., 0], s[..., 1], s[..., 2]
    return np.stack([np.full_like(x, K0), -K1 * y, K1 * z, -K1 * x, K2 * x * y, -K2 * y * z,
                     K20 * (3 * z * z - 1), -K2 * z * x, K22 * (x * x - y * y)], -1)


def a_hat():
    return np.array([math.pi] + [2 * math.pi / 3] * 3 + [math.pi / 4] * 5)


def lp_first_moment(c):
    """Σ L d dω (world x, y, z) up to k1, from lightprobe radiance coefficients."""
    return np.array([c[1], c[2], c[3]])


def cmgen_first_moment(c):
    """Σ E s dω (cube s.x, s.y, s.z) up to a factor, from cmgen coefficients."""
    return np.array([-c[3], -c[1], c[2]])


def signed_permutations():
    """All 48 signed permutation matrices (rotations and reflections that map axes onto axes)."""
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product([1.0, -1.0], repeat=3):
            p = np.zeros((3, 3))
            for i, (j, sg) in enumerate(zip(perm, signs)):
                p[i, j] = sg
            yield p


def moment_cos(p, m_world, m_cube):
    pred = p @ m_world
    return float(pred @ m_cube) / max(np.linalg.norm(pred) * np.linalg.norm(m_cube), 1e-300)


def best_frame(cc, d, ref, dw):
    """The signed permutation P (s = P d) under which cmgen's 9 coefficients fit the reference best."""
    return min(((nrmse(np.einsum("hwk,kc->hwc", cmgen_basis(np.einsum("ij,hwj->hwi", p, d)), cc) / math.pi,
                       ref, dw), p) for p in signed_permutations()), key=lambda t: t[0])


def parse_cmgen(text):
    rows = []
    for line in text.splitlines():
        m = re.match(r"\s*\(\s*([-+0-9.eE]+),\s*([-+0-9.eE]+),\s*([-+0-9.eE]+)\)", line)
        if m:
            rows.append([float(g) for g in m.groups()])
    if len(rows) != 9:
        raise ValueError(f"expected 9 cmgen coefficients, got {len(rows)}")
    return np.array(rows)


def timed(cmd, runs):
    times, last = [], None
    for _ in range(runs):
        t = time.perf_counter()
        last = subprocess.run(cmd, capture_output=True, text=True)
        times.append(time.perf_counter() - t)
        if last.returncode != 0:
            raise RuntimeError(f"{' '.join(map(str, cmd))} failed:\n{last.stderr[-2000:]}")
    return statistics.median(times), last


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--maps", required=True)
    ap.add_argument("--lightprobe", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--skip-cmgen", default="", help="reason cmgen is skipped (set by tools/bench-illum)")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    maps = sorted(Path(a.maps).glob("*.exr"))
    cmgen = None if a.skip_cmgen else shutil.which("cmgen")
    skip = a.skip_cmgen or ("" if cmgen else "cmgen not on PATH")
    d, dw = latlong_normals(64, 32)
    rows = []
    for m in maps:
        name = m.stem
        mdir = out / name
        ref_dir = mdir / "reference"
        subprocess.run([a.lightprobe, "prefilter", str(m), "--order", "2", "--max-lights", "0", "--glossy", "",
                        "--reference", "--out", str(ref_dir)], check=True, capture_output=True)
        ref = read_exr(ref_dir / "diffuse_reference.exr")
        lp_t, lp_run = timed([a.lightprobe, "prefilter", str(m), "--order", "2", "--max-lights", "0", "--glossy", "",
                         "--out", str(mdir / "lightprobe")], a.runs)
        sh = json.loads((mdir / "lightprobe" / "sh.json").read_text())
        assert sh["order"] == 2 and sh["basis"] == "real-orthonormal-y-polar" and not sh["lights_subtracted"]
        lc = np.array(sh["coefficients"])
        lp_e = np.einsum("hwk,kc->hwc", lp_basis(d), lc * a_hat()[:, None])
        row = {"map": name, "lightprobe_s": lp_t, "lightprobe_nrmse": nrmse(lp_e / math.pi, ref, dw)}
        # What lightprobe reports itself: sh.json's error of the diffuse.exr it
        # wrote, RMS over the *mean* irradiance (not this script's nrmse, which
        # divides by the RMS of the reference).
        row["lightprobe_says_nrmse"] = sh.get("error", {}).get("rms_over_mean")
        if cmgen:
            for key, extra in [("cmgen", []), ("cmgen_nowindow", ["--sh-window=no"]),
                               ("cmgen_nowindow_1024", ["--sh-window=no", "--size=1024"])]:
                txt = mdir / f"{key}.txt"
                t, _ = timed([cmgen, "-q", "--sh=3", "--sh-irradiance", "--no-mirror", *extra,
                              f"--sh-output={txt}", str(m)], a.runs)
                cc = parse_cmgen(txt.read_text())
                s = np.einsum("ij,hwj->hwi", CMGEN_FRAME, d)
                e = np.einsum("hwk,kc->hwc", cmgen_basis(s), cc)
                row[f"{key}_s"] = t
                row[f"{key}_nrmse"] = nrmse(e / math.pi, ref, dw)
                row[f"{key}_corr"] = float(np.corrcoef(e.ravel(), ref.ravel())[0, 1])
                if key == "cmgen_nowindow":
                    lum = np.array([0.2126, 0.7152, 0.0722])
                    row["moment_cos"] = moment_cos(CMGEN_FRAME, lp_first_moment(lc @ lum),
                                                   cmgen_first_moment(cc @ lum))
                    e_best, p = best_frame(cc, d, ref, dw)
                    row["frame_fit_nrmse"] = e_best
                    row["frame_fit_matches"] = bool(np.array_equal(p, CMGEN_FRAME))
                    row["frame_fit"] = p.tolist()
                    # Negative control: the same coefficients with s = d (no z flip) must be clearly worse.
                    e_ctl = np.einsum("hwk,kc->hwc", cmgen_basis(d), cc)
                    row["control_nrmse"] = nrmse(e_ctl / math.pi, ref, dw)
                    # All 9 coefficients: cmgen's in lightprobe's basis (least squares over the
                    # normals, Y_f(Md) = Y_lp(d) X), divided by A_l, against lightprobe's radiance SH.
                    x, *_ = np.linalg.lstsq(lp_basis(d).reshape(-1, 9), cmgen_basis(s).reshape(-1, 9), rcond=None)
                    conv = (x @ cc) / a_hat()[:, None]
                    row["coeff_rel_diff"] = float(np.linalg.norm(conv - lc) / np.linalg.norm(lc))
                    # Band 0: both are ∫L dω up to the constant; the ratio checks the A_0 = pi scaling.
                    row["l00_ratio"] = float((cc[0] / (lc[0] * math.pi)) @ lum)
        rows.append(row)
        print(json.dumps(row), file=sys.stderr)
    version = ""
    if cmgen:
        pkg = subprocess.run(["dpkg-query", "-W", "-f=${Version}", "libfilament-tools"], capture_output=True, text=True)
        version = pkg.stdout.strip()
    (out / "report.json").write_text(json.dumps({"rows": rows, "cmgen": cmgen, "cmgen_version": version,
                                                 "skipped": skip, "frame": CMGEN_FRAME.tolist()}, indent=2))
    md = ["# SH9 irradiance: lightprobe against cmgen", "", stamp(), ""]
    md.append(f"{len(maps)} maps from {a.maps}; reference: lightprobe's brute force on 64×32 normals "
              "(`diffuse_reference.exr`, E/π). Times: whole CLI, wall clock, median of "
              f"{a.runs} runs; lightprobe's includes its own brute-force nrmse check and writing every diffuse format.")
    md.append("")
    if skip:
        md += [f"cmgen skipped: {skip}", ""]
    else:
        md += [f"cmgen: {cmgen}, libfilament-tools {version}; "
               f"frame s = {CMGEN_FRAME.tolist()} · d. cmgen's coefficients are E_lm = Â_l L_lm (Â = π, 2π/3, π/4; "
               "no 1/π, no basis pre-scaling) in the z-polar real SH with the Condon–Shortley phase over s "
               "(tools/bench/illum_peers.py's docstring has the derivation and the checks).", ""]
    head = "map | lightprobe nrmse (its sh.json RMS/mean) | lightprobe s"
    sep = "---|---|---"
    if not skip:
        head += (" | cmgen nrmse | cmgen corr | cmgen s | cmgen --sh-window=no nrmse | s | time ratio cmgen/lightprobe"
                 " | --sh-window=no --size=1024 nrmse | s"
                 " | best of 48 frames is ours | band-1 moment cos | E00/(π L00) | 9-coeff rel. diff"
                 " | control nrmse (s = d)")
        sep += "|---" * 12
    md += [head, sep]
    for r in rows:
        own = r["lightprobe_says_nrmse"]
        own = f"{own * 100:.3f}%" if own is not None else "?"
        line = f"{r['map']} | {r['lightprobe_nrmse'] * 100:.3f}% ({own}) | {r['lightprobe_s']:.3f}"
        if not skip:
            line += (f" | {r['cmgen_nrmse'] * 100:.3f}% | {r['cmgen_corr']:.4f} | {r['cmgen_s']:.3f}"
                     f" | {r['cmgen_nowindow_nrmse'] * 100:.3f}% | {r['cmgen_nowindow_s']:.3f}"
                     f" | {r['cmgen_s'] / r['lightprobe_s']:.2f}"
                     f" | {r['cmgen_nowindow_1024_nrmse'] * 100:.3f}% | {r['cmgen_nowindow_1024_s']:.3f}"
                     f" | {'yes' if r['frame_fit_matches'] else 'NO'} | {r['moment_cos']:.4f}"
                     f" | {r['l00_ratio']:.4f} | {r['coeff_rel_diff'] * 100:.2f}% | {r['control_nrmse'] * 100:.1f}%")
        md.append(line)
    (out / "report.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()

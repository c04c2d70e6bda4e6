#!/usr/bin/env python3
"""Side-by-side calibration benchmark: `lightprobe calibrate` against OpenCV's
calibrateCamera (on lightprobe's own corners, and end to end with OpenCV's two
chessboard detectors) and against mrcal, on OpenCV's real `left*.jpg` views and
on a simulated set with a known camera (`lightprobe bench calib`).

Every calibration fits the same model: pinhole with OpenCV's five distortion
coefficients (k1 k2 p1 p2 k3); the real set also fixes fx/fy as OpenCV's shipped
result did (CALIB_FIX_ASPECT_RATIO; mrcal has no such constraint, so its fx and
fy stay free). RMS is OpenCV's convention everywhere: sqrt(mean |residual|²) per
corner. "RMS, common corners" scores every tool's intrinsics on one corner set
(lightprobe's; OpenCV's classic detector if lightprobe gave none) with the
per-view poses refit (cv2.solvePnP) on a flat board. Times are wall clock, the
median of --runs runs. A benchmark, not a test: nothing asserts.

    calib_peers.py --lightprobe BIN --out DIR [--real DIR] [--sim DIR] [--runs 3] [--lightprobe-error WHY]
    calib_peers.py opencv-e2e {sb,classic} GLOB BOARD FIX_ASPECT VNL   (the timed OpenCV command)
    calib_peers.py mrcal-residuals MODEL     (run by /usr/bin/python3, which has mrcal)
"""
import argparse
import fnmatch
import glob
import json
import math
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from stamp import stamp  # noqa: E402

REAL_REF_FX = 535.9
MRCAL_PY = "/usr/bin/python3"  # mrcal's own interpreter (Debian python3-mrcal)


# --- boards, corners ---------------------------------------------------------------------------

def parse_board(spec):
    """`chessboard:COLSxROWS:SQUARE_M` -> (cols, rows, square)."""
    kind, grid, square = spec.split(":")[:3]
    if kind != "chessboard":
        raise ValueError(f"only chessboard boards are benchmarked, not {spec!r}")
    cols, rows = (int(v) for v in re.split("[xX]", grid))
    return cols, rows, float(square)


def object_points(board):
    """OpenCV's order: corner (i, j) at (i·s, j·s, 0), row by row, i fastest."""
    cols, rows, s = board
    j, i = np.mgrid[:rows, :cols]
    return np.stack([i.ravel() * s, j.ravel() * s, np.zeros(cols * rows)], -1).astype(np.float32)


def read_vnl(path):
    """mrcal's corners cache: `filename x y level` rows. Returns [(filename, xy or None)] in file
    order; xy is (N, 2) float32 with NaN for skipped corners, None for a view without a board."""
    views, order = {}, []
    for line in Path(path).read_text().splitlines():
        f = line.split()
        if not f or f[0].startswith("#"):
            continue
        name = f[0]
        if name not in views:
            views[name] = []
            order.append(name)
        ok = len(f) >= 3 and f[1] != "-" and f[2] != "-" and not (len(f) > 3 and (f[3] == "-" or float(f[3]) < 0))
        views[name].append((float(f[1]), float(f[2])) if ok else (math.nan, math.nan))
    out = []
    for name in order:
        xy = np.array(views[name], dtype=np.float32)
        out.append((name, None if len(xy) <= 1 and np.isnan(xy).all() else xy))
    return out


def write_vnl(path, views):
    with open(path, "w") as fh:
        fh.write("# filename x y level\n")
        for name, xy in views:
            if xy is None:
                fh.write(f"{name} - - -\n")
            else:
                for x, y in xy:
                    fh.write(f"{name} - - -\n" if np.isnan(x) else f"{name} {x:.4f} {y:.4f} 0\n")


def calib_inputs(views, board):
    """Object and image points per view with a board (skipped corners dropped)."""
    obj = object_points(board)
    ops, ips, names = [], [], []
    for name, xy in views:
        if xy is None:
            continue
        if len(xy) != len(obj):
            raise ValueError(f"{name}: {len(xy)} corners, the board has {len(obj)}")
        ok = ~np.isnan(xy[:, 0])
        if ok.sum() >= 6:
            ops.append(obj[ok])
            ips.append(xy[ok].reshape(-1, 1, 2))
            names.append(name)
    return ops, ips, names


def cv2_flags(fix_aspect):
    import cv2

    return cv2.CALIB_FIX_ASPECT_RATIO if fix_aspect else 0


def initial_k(fix_aspect):
    # CALIB_FIX_ASPECT_RATIO keeps the fx/fy of the matrix passed in: 1 here, as OpenCV's sample.
    return np.eye(3) if fix_aspect else None


def common_rms(k, dist, ops, ips):
    """RMS (per corner) of (k, dist) on the given corners, each view's pose refit by solvePnP."""
    import cv2

    k, dist = np.asarray(k, float), np.asarray(dist, float).ravel()
    se, n = 0.0, 0
    for op, ip in zip(ops, ips):
        ok, rvec, tvec = cv2.solvePnP(op, ip, k, dist, flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok:
            return None
        ok, rvec, tvec = cv2.solvePnP(op, ip, k, dist, rvec, tvec, True, cv2.SOLVEPNP_ITERATIVE)
        proj, _ = cv2.projectPoints(op, rvec, tvec, k, dist)
        se += float(np.sum((proj - ip) ** 2))
        n += len(op)
    return math.sqrt(se / n)


# --- the OpenCV peers -----------------------------------------------------------------------------

def opencv_e2e(detector, pattern, board_spec, fix_aspect, vnl_out):
    """The OpenCV end-to-end peer as one command: load, detect, refine, calibrate. The corners go to
    VNL_OUT (untimed), so other tools can be scored on them."""
    import cv2

    board = parse_board(board_spec)
    fix_aspect = fix_aspect == "1"
    size = (board[0], board[1])
    t0 = time.perf_counter()
    paths = sorted(glob.glob(pattern))
    grays = [cv2.imread(p, cv2.IMREAD_GRAYSCALE) for p in paths]
    t1 = time.perf_counter()
    views = []
    for p, g in zip(paths, grays):
        if detector == "sb":
            ok, c = cv2.findChessboardCornersSB(g, size, 0)
        else:
            ok, c = cv2.findChessboardCorners(
                g, size, cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK)
            if ok:
                c = cv2.cornerSubPix(g, c, (5, 5), (-1, -1),
                                     (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.0001))
        views.append((p, c.reshape(-1, 2).astype(np.float32) if ok else None))
    t2 = time.perf_counter()
    ops, ips, names = calib_inputs(views, board)
    wh = grays[0].shape[::-1]
    rms, k, dist, _, _ = cv2.calibrateCamera(ops, ips, wh, initial_k(fix_aspect), None, flags=cv2_flags(fix_aspect))
    t3 = time.perf_counter()
    write_vnl(vnl_out, views)
    sd = cv2.calibrateCameraExtended(ops, ips, wh, initial_k(fix_aspect), None, flags=cv2_flags(fix_aspect))[5]
    print(json.dumps({"load": t1 - t0, "detect": t2 - t1, "calibrate": t3 - t2, "rms": rms,
                      "k": k.tolist(), "dist": dist.ravel().tolist(), "std": sd.ravel()[:4].tolist(),
                      "views": len(names), "of": len(paths),
                      "missed": [os.path.basename(p) for p, c in views if c is None],
                      "threads": cv2.getNumThreads(), "version": cv2.__version__}))


def run_opencv_on_vnl(views, board, wh, fix_aspect, runs):
    """cv2.calibrateCamera on lightprobe's corners; the call alone is timed."""
    import cv2

    ops, ips, names = calib_inputs(views, board)
    rows = []
    for fa in ([fix_aspect, False] if fix_aspect else [False]):
        walls = []
        for _ in range(runs):
            t0 = time.perf_counter()
            rms, k, dist, _, _ = cv2.calibrateCamera(ops, ips, wh, initial_k(fa), None, flags=cv2_flags(fa))
            walls.append(time.perf_counter() - t0)
        sd = cv2.calibrateCameraExtended(ops, ips, wh, initial_k(fa), None, flags=cv2_flags(fa))[5]
        rows.append(row(f"OpenCV {cv2.__version__} calibrateCamera" + (", fx/fy free" if fix_aspect and not fa else ""),
                        "lightprobe", "calibrateCamera call, in process", k, dist, rms, len(names), len(views),
                        walls, std=sd.ravel()[:4].tolist(), threads=cv2.getNumThreads()))
    return rows


def run_opencv_e2e(ds, runs, out):
    rows, errors = [], []
    for det, label in (("sb", "findChessboardCornersSB"), ("classic", "findChessboardCorners + cornerSubPix (5,5)")):
        vnl = out / f"opencv-{det}-corners.vnl"
        cmd = [sys.executable, __file__, "opencv-e2e", det, ds["glob"], ds["board_spec"],
               "1" if ds["fix_aspect"] else "0", vnl]
        try:
            walls, stdout = timed(cmd, runs)
        except RuntimeError as e:
            errors.append(f"OpenCV end to end ({label}) failed: {e}")
            continue
        r = json.loads(stdout.strip().splitlines()[-1])
        rows.append(row(f"OpenCV {r['version']} {label}", "own", "full command (python + load + detect + calibrate)",
                        r["k"], r["dist"], r["rms"], r["views"], r["of"], walls, std=r["std"], missed=r["missed"],
                        threads=r["threads"], in_process={s: r[s] for s in ("load", "detect", "calibrate")},
                        vnl=str(vnl)))
    return rows, errors


# --- lightprobe -------------------------------------------------------------------------------------

def read_camera_yml(path):
    import cv2

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    if not fs.isOpened():
        raise RuntimeError(f"cannot read {path}")
    k, dist = fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat()
    rms = fs.getNode("avg_reprojection_error").real()
    wh = (int(fs.getNode("image_width").real()), int(fs.getNode("image_height").real()))
    fs.release()
    if k is None or dist is None:
        raise RuntimeError(f"{path}: no camera_matrix or distortion_coefficients")
    return k, dist.ravel(), rms, wh


def run_lightprobe(lp, ds, runs, out):
    """`lightprobe calibrate`; returns (row or None, its corners or None, error or None). lp is None
    when the build failed (`--lightprobe-error`)."""
    d = out / "lightprobe"
    shutil.rmtree(d, ignore_errors=True)  # never score a previous run's files
    d.mkdir(parents=True)
    if lp is None:
        return None, None, "lightprobe not run"
    cmd = [lp, "calibrate", "--images", ds["glob"], "--board", ds["board_spec"], "--model", "pinhole5",
           *(["--fix-aspect"] if ds["fix_aspect"] else []), "--out", d / "camera.yml"]
    try:
        walls, _ = timed(cmd, runs)
        k, dist, rms, wh = read_camera_yml(d / "camera.yml")
        views = read_vnl(d / "corners.vnl") if (d / "corners.vnl").is_file() else None
    except RuntimeError as e:
        return None, None, f"lightprobe failed: {e}"
    if views is None:
        return None, None, f"lightprobe wrote no {d / 'corners.vnl'}"
    used = sum(xy is not None for _, xy in views)
    return (row("lightprobe", "own", "full command (load + detect + calibrate + write)", k, dist, rms, used,
                len(views), walls, missed=[os.path.basename(n) for n, xy in views if xy is None],
                image_size=list(wh)),
            views, None)


# --- mrcal --------------------------------------------------------------------------------------------

def mrcal_version():
    try:
        return subprocess.run(["dpkg-query", "-W", "-f", "${Version}", "mrcal"], capture_output=True,
                              text=True).stdout.strip() or "?"
    except OSError:
        return "?"


def mrcal_cache(vnl, abs_glob, out):
    """A corners cache that mrcal 2.2 matches against `abs_glob`. mrcal resolves a cached filename as
    given if it is absolute or exists relative to its working directory, else relative to the cache's
    folder, and keeps it only if its absolute path fnmatches the glob (a relative glob gets a "*/"
    prefix, so one with "../" never matches). If lightprobe's names pass that rule its file is used as
    is; otherwise a copy with absolute paths (matched by basename to the globbed files) is written."""
    views = read_vnl(vnl)

    def canonical(name):
        if name.startswith("/") or os.path.isfile(name):
            return os.path.abspath(os.path.normpath(name))
        return os.path.abspath(os.path.join(os.path.dirname(str(vnl)), name))

    names = [n for n, xy in views if xy is not None]
    if names and all(fnmatch.fnmatch(canonical(n), abs_glob) for n in names):
        return vnl, None
    by_base = {os.path.basename(p): p for p in glob.glob(abs_glob)}
    fixed, lost = [], set()
    for line in Path(vnl).read_text().splitlines():  # rename only: the numbers go through untouched
        f = line.split(None, 1)
        if not f or f[0].startswith("#"):
            fixed.append(line)
            continue
        c = canonical(f[0])
        p = c if fnmatch.fnmatch(c, abs_glob) else by_base.get(os.path.basename(f[0]))
        if p is None:
            lost.add(f[0])
        else:
            fixed.append(f"{p} {f[1] if len(f) > 1 else ''}")
    copy = out / "corners-abs.vnl"
    copy.write_text("\n".join(fixed) + "\n")
    note = (f"lightprobe's corners.vnl names (e.g. {names[0] if names else '?'}) do not match the glob under "
            f"mrcal's rule; mrcal read a copy with absolute paths ({copy})")
    if lost:
        note += f"; {len(lost)} names matched no globbed file and were dropped"
    return copy, note


def run_mrcal(ds, vnl, corners_from, wh, runs, out):
    exe = shutil.which("mrcal-calibrate-cameras")
    if not exe:
        return [], ["mrcal not measured: mrcal-calibrate-cameras not found (tools/bench-calib installs the "
                    "Debian package mrcal with apt-get when run as root)"]
    if vnl is None:
        return [], ["mrcal not measured: no corners (it reads a corners cache; neither lightprobe nor "
                    "OpenCV's classic detector produced one)"]
    cols, rows_n, square = ds["board"]
    abs_glob = os.path.abspath(ds["glob"])
    cache, note = mrcal_cache(vnl, abs_glob, out)
    notes = [note] if note else []
    variants = {"defaults (board warp, outlier rejection, regularization)": [],
                "flat board, no outlier rejection, no regularization":
                    ["--skip-calobject-warp-solve", "--skip-outlier-rejection", "--skip-regularization"]}
    result = []
    for i, (label, extra) in enumerate(variants.items()):
        d = out / f"mrcal-{i}"
        shutil.rmtree(d, ignore_errors=True)
        d.mkdir(parents=True)
        # --focal is only the seed; the image width (a ~53° field of view) is a neutral guess.
        cmd = [exe, "--corners-cache", cache, "--lensmodel", "LENSMODEL_OPENCV5", "--focal", str(wh[0]),
               "--object-spacing", repr(square), "--object-width-n", str(cols), "--object-height-n", str(rows_n),
               "--imagersize", str(wh[0]), str(wh[1]), "--outdir", d, *extra, abs_glob]
        try:
            walls, stdout, stderr = timed(cmd, runs, want_stderr=True)
        except RuntimeError as e:
            notes.append(f"mrcal ({label}) failed: {e}")
            continue
        model = d / "camera-0.cameramodel"
        try:
            k, dist = read_cameramodel(model)
        except (OSError, ValueError) as e:
            notes.append(f"mrcal ({label}): cannot read {model}: {e}")
            continue
        own = [float(v) for v in re.findall(r"## RMS error: (\S+)", stderr)]
        outl = re.search(r"Noutliers: (\d+) out of (\d+)", stdout)
        res = mrcal_residuals(model)
        rms = res["rms_corner"] if res else None
        if res is None:
            notes.append(f"mrcal ({label}): could not recompute residuals with {MRCAL_PY}; its RMS column is "
                         "mrcal's own per-coordinate figure × √2")
            rms = own[-1] * math.sqrt(2) if own else None
        result.append(row(f"mrcal {mrcal_version()} {label}", corners_from,
                          "full command (python + read cache + solve + write)", k, dist, rms,
                          res["views"] if res else None, len(read_vnl(cache)), walls,
                          mrcal_rms_per_coordinate=own[-1] if own else None,
                          outliers=f"{outl.group(1)}/{outl.group(2)}" if outl else None,
                          command=" ".join(map(str, cmd))))
    return result, notes


def read_cameramodel(path):
    """fx fy cx cy and the distortion from a .cameramodel (a Python-literal dict; only the two keys
    needed are read, as the optimization_inputs blob that follows them is large)."""
    text = Path(path).read_text()
    lens = re.search(r"'lensmodel':\s*'([^']+)'", text)
    vals = re.search(r"'intrinsics':\s*\[([^\]]*)\]", text)
    if not lens or not vals:
        raise ValueError("no 'lensmodel' or 'intrinsics'")
    if lens.group(1) != "LENSMODEL_OPENCV5":
        raise ValueError(f"lens model {lens.group(1)}")
    fx, fy, cx, cy, *dist = (float(v) for v in vals.group(1).replace(",", " ").split())
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]]), np.array(dist)


def mrcal_residuals(model):
    try:
        p = subprocess.run([MRCAL_PY, __file__, "mrcal-residuals", str(model)], capture_output=True, text=True)
        return json.loads(p.stdout.strip().splitlines()[-1]) if p.returncode == 0 else None
    except (OSError, ValueError, IndexError):
        return None


def mrcal_residuals_main(model):
    """OpenCV-convention RMS of a mrcal solve, outliers excluded (mrcal reports per coordinate)."""
    import mrcal

    oi = mrcal.cameramodel(model).optimization_inputs()
    r = mrcal.residuals_chessboard(oi)
    print(json.dumps({"rms_corner": float(np.sqrt(np.mean(np.sum(r * r, -1)))),
                      "rms_coordinate": float(np.sqrt(np.mean(r * r))), "corners": int(len(r)),
                      "views": int(len(oi["observations_board"]))}))


# --- timing, rows, report -----------------------------------------------------------------------------

def timed(cmd, runs, want_stderr=False):
    """Wall times of `runs` runs of cmd; the last run's stdout (and stderr). On failure the command's
    stderr goes to ours and RuntimeError carries its last line."""
    walls, p = [], None
    for _ in range(runs):
        t0 = time.perf_counter()
        try:
            p = subprocess.run([str(c) for c in cmd], capture_output=True, text=True)
        except OSError as e:
            raise RuntimeError(f"{cmd[0]}: {e}") from e
        walls.append(time.perf_counter() - t0)
        if p.returncode != 0:
            err = (p.stderr or p.stdout).strip()
            sys.stderr.write(f"calib_peers.py: {' '.join(map(str, cmd))}: exit {p.returncode}\n{err}\n")
            last = err.splitlines()[-1] if err else "(no output)"
            raise RuntimeError(f"exit {p.returncode}: {last}")
    return (walls, p.stdout, p.stderr) if want_stderr else (walls, p.stdout)


def row(tool, corners, timed_what, k, dist, rms, views, of, walls, **extra):
    k = np.asarray(k, float)
    r = {"tool": tool, "corners": corners, "timed": timed_what, "fx": k[0, 0], "fy": k[1, 1], "cx": k[0, 2],
         "cy": k[1, 2], "dist": [float(v) for v in np.ravel(dist)], "rms": rms, "views": views, "of": of,
         "median_s": float(np.median(walls)) if walls else None, "runs_s": walls}
    r.update(extra)
    return r


def fmt(v, nd=2):
    return "" if v is None else f"{v:.{nd}f}"


def fmt_s(s):
    return "" if s is None else (f"{s:.3f}" if s >= 0.1 else f"{s:.4f}")


def fmt_ms(s):
    return f"{s * 1000:.0f}" if s >= 0.1 else f"{s * 1000:.1f}"


def sigma_f(std):
    """OpenCV's σ of the focal length: of fx, or of fy under CALIB_FIX_ASPECT_RATIO (fx = a·fy, σ fx 0)."""
    return std[0] if std[0] > 0 else std[1]


def pct(a, b):
    return f"{100 * (a - b) / b:+.2f}%"


def dataset_md(ds, rows, notes):
    lp = next((r for r in rows if r["tool"] == "lightprobe"), None)
    sim = ds["truth"] is not None
    errcols = ["Δfx", "Δfy", "Δcx", "Δcy"] if sim else ["Δfx vs 535.9"]
    md = [f"## {ds['title']}", "", ds["desc"], "",
          "| tool | corners | views | fx | fy | cx | cy | RMS (px) | RMS, common corners | σ f (cv2) | time (s) "
          "| timed | time / lightprobe | " + " | ".join(errcols) + " |",
          "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|" + "---:|" * len(errcols)]
    for r in rows:
        if sim:
            t = ds["truth"]
            errs = [pct(r[c], t[c]) for c in ("fx", "fy", "cx", "cy")]
        else:
            errs = [pct(r["fx"], REAL_REF_FX)]
        ratio = f"{r['median_s'] / lp['median_s']:.2f}×" if lp and r["median_s"] and r is not lp else ""
        views = "" if r["views"] is None else (f"{r['views']}/{r['of']}" if r["of"] else str(r["views"]))
        std = fmt(sigma_f(r["std"]), 3) if r.get("std") else ""
        md.append(f"| {r['tool']} | {r['corners']} | {views} | {fmt(r['fx'])} | {fmt(r['fy'])} | {fmt(r['cx'])} | "
                  f"{fmt(r['cy'])} | {fmt(r['rms'], 3)} | {fmt(r.get('common_rms'), 3)} | {std} | "
                  f"{fmt_s(r['median_s'])} | {r['timed']} | {ratio} | " + " | ".join(errs) + " |")
    md += [""] + [f"- {n}" for n in notes]
    return md


def run_dataset(ds, lp, lp_error, runs, out):
    out.mkdir(parents=True, exist_ok=True)
    notes, rows = [], []
    lp_row, lp_views, err = run_lightprobe(lp, ds, runs, out)
    if err and lp_error:
        err = f"lightprobe not run: {lp_error}"
    if err:
        notes.append(err)
    else:
        rows.append(lp_row)
    wh = ds["size"]
    if lp_views is not None:
        rows += run_opencv_on_vnl(lp_views, ds["board"], wh, ds["fix_aspect"], runs)
    else:
        notes.append("OpenCV calibrateCamera on lightprobe's corners not measured: no corners.vnl")
    e2e, errs = run_opencv_e2e(ds, runs, out)
    rows += e2e
    notes += errs
    classic = next((r for r in e2e if "cornerSubPix" in r["tool"]), None)
    if lp_views is not None:
        vnl, common, common_from = out / "lightprobe" / "corners.vnl", lp_views, "lightprobe's"
    elif classic:
        vnl, common_from = Path(classic["vnl"]), "OpenCV classic's"
        common = read_vnl(vnl)
        if shutil.which("mrcal-calibrate-cameras"):
            notes.append("mrcal ran on OpenCV's classic-detector corners (lightprobe gave none)")
    else:
        vnl, common, common_from = None, None, None
    mr, mnotes = run_mrcal(ds, vnl, "lightprobe" if lp_views is not None else "OpenCV classic", wh, runs, out)
    rows += mr
    notes += mnotes
    if ds["ref"]:
        rows.append(ds["ref"])
    if common is not None:
        ops, ips, _ = calib_inputs(common, ds["board"])
        for r in rows:
            k = np.array([[r["fx"], 0, r["cx"]], [0, r["fy"], r["cy"]], [0, 0, 1]])
            r["common_rms"] = common_rms(k, r["dist"], ops, ips)
        notes.append(f"RMS, common corners: each row's intrinsics and distortion on {common_from} corners, "
                     "poses refit per view (cv2.solvePnP, flat board).")
    for r in rows:
        if r.get("missed"):
            notes.append(f"{r['tool']}: no board found in {', '.join(r['missed'])}")
        if r.get("std"):
            notes.append(f"{r['tool']}: OpenCV σ (calibrateCameraExtended) fx {r['std'][0]:.3f}, fy {r['std'][1]:.3f},"
                         f" cx {r['std'][2]:.3f}, cy {r['std'][3]:.3f} px")
        if r.get("mrcal_rms_per_coordinate") is not None:
            notes.append(f"{r['tool']}: mrcal's own RMS (per coordinate) {r['mrcal_rms_per_coordinate']:.4f} px"
                         + (f", outliers {r['outliers']}" if r.get("outliers") else ""))
        if r.get("in_process"):
            ip = r["in_process"]
            notes.append(f"{r['tool']}: in process load {fmt_ms(ip['load'])}, detect {fmt_ms(ip['detect'])}, "
                         f"calibrate {fmt_ms(ip['calibrate'])} ms ({r['threads']} threads)")
    return rows, notes


def real_dataset(folder):
    """OpenCV's left*.jpg and its shipped result, calibrated with CALIB_FIX_ASPECT_RATIO."""
    import cv2

    folder = Path(folder)
    pattern = str(folder / "left*.jpg")
    n = len(glob.glob(pattern))
    if n == 0:
        return None, f"real set not measured: no {pattern}"
    ref = None
    yml = folder / "left_intrinsics.yml"
    if yml.is_file():
        k, dist, rms, _ = read_camera_yml(yml)
        ref = row("OpenCV's shipped result (left_intrinsics.yml)", "OpenCV 4.6 sample", "", k, dist, rms,
                  n, n, [])
    first = cv2.imread(sorted(glob.glob(pattern))[0], cv2.IMREAD_GRAYSCALE)
    board_spec = "chessboard:9x6:0.025"
    return {"name": "real", "title": f"Real: OpenCV's left*.jpg ({n} views)", "glob": pattern,
            "board_spec": board_spec, "board": parse_board(board_spec), "fix_aspect": True,
            "size": first.shape[::-1], "truth": None, "ref": ref,
            "desc": f"{n} views {first.shape[1]}×{first.shape[0]}, 9×6 inner corners, 25 mm squares; "
                    "CALIB_FIX_ASPECT_RATIO (`--fix-aspect`) as in OpenCV's shipped result "
                    f"(fx = fy = {REAL_REF_FX}, RMS 0.393 with cornerSubPix (11,11))."}, None


def sim_dataset(folder):
    folder = Path(folder)
    tj = folder / "truth.json"
    if not tj.is_file():
        return None, f"simulated set not measured: no {tj} (`lightprobe bench calib` failed or was not run)"
    t = json.loads(tj.read_text())
    pattern = str(folder / "views" / "view-*.png")
    n = len(glob.glob(pattern))
    if n == 0:
        return None, f"simulated set not measured: no {pattern}"
    return {"name": "sim", "title": f"Simulated: `lightprobe bench calib` ({n} views)", "glob": pattern,
            "board_spec": t["board"], "board": parse_board(t["board"]), "fix_aspect": False,
            "size": (int(t["width"]), int(t["height"])), "truth": t, "ref": None,
            "desc": f"{n} views {t['width']}×{t['height']}, board {t['board']}; truth fx {t['fx']}, fy {t['fy']}, "
                    f"cx {t['cx']}, cy {t['cy']}, distortion {t['distortion']}. fx/fy free. "
                    "Δ = (estimate − truth) / truth."}, None


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "opencv-e2e":
        return opencv_e2e(*sys.argv[2:7])
    if len(sys.argv) > 1 and sys.argv[1] == "mrcal-residuals":
        return mrcal_residuals_main(sys.argv[2])
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--lightprobe", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--real", type=Path, default=Path("tests/data/valid/calib/opencv-left"))
    ap.add_argument("--sim", type=Path, help="the folder `lightprobe bench calib --out` wrote")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--lightprobe-error", metavar="WHY", help="lightprobe is unavailable (e.g. its build failed): "
                    "report WHY and run the peers alone")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    import cv2

    meta = {"cores": os.cpu_count(), "runs": args.runs, "opencv": cv2.__version__,
            "opencv_threads": cv2.getNumThreads(),
            "mrcal": mrcal_version() if shutil.which("mrcal-calibrate-cameras") else None}
    md = [f"# Calibration peers: {meta['cores']} cores, median of {args.runs} runs", "", stamp(), "",
          f"OpenCV {meta['opencv']} (Python, {meta['opencv_threads']} threads); "
          f"mrcal {meta['mrcal'] or 'not installed'}. Model: pinhole + k1 k2 p1 p2 k3. RMS is per corner "
          "(OpenCV's convention; mrcal's own figure is per coordinate, about 1/√2 of it, and is in the notes). "
          "`calibrateCamera` on lightprobe's corners is timed alone; every other time is a whole command.", ""]
    report = {"meta": meta, "datasets": {}}
    for make, folder in ((real_dataset, args.real), (sim_dataset, args.sim)):
        if folder is None:
            md += ["- simulated set not measured: no --sim", ""]
            report["datasets"]["sim"] = {"skipped": "no --sim"}
            continue
        ds, why = make(folder)
        if ds is None:
            md += [f"- {why}", ""]
            report["datasets"][make.__name__.split("_")[0]] = {"skipped": why}
            continue
        lp = None if args.lightprobe_error else args.lightprobe
        rows, notes = run_dataset(ds, lp, args.lightprobe_error or ("no --lightprobe" if lp is None else None),
                                  args.runs, args.out / f"peers-{ds['name']}")
        md += dataset_md(ds, rows, notes) + [""]
        report["datasets"][ds["name"]] = {
            "title": ds["title"], "glob": ds["glob"], "board": ds["board_spec"], "fix_aspect": ds["fix_aspect"],
            "size": list(ds["size"]), "truth": ds["truth"], "rows": rows, "notes": notes}
    text = "\n".join(md) + "\n"
    (args.out / "report.md").write_text(text)
    (args.out / "report.json").write_text(json.dumps(report, indent=1, default=float))
    print(text)


if __name__ == "__main__":
    main()

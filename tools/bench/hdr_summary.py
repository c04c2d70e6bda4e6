#!/usr/bin/env python3
"""Summary of a multi-scene `tools/bench-hdr` run: one row per scene, each
tool's median and p95 relative error against the simulator's truth, which
tool is lowest, and lightprobe's merge throughput against OpenCV's.

    hdr_summary.py OUT SCENE...     (reads OUT/SCENE/report.json, writes OUT/report.{md,json})
"""
import json
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from stamp import stamp  # noqa: E402

LP = "lightprobe merge"
METRICS = ("median", "p95", "mean")
LP_FOLD = "in-process merge (frames decoded; fold + output allocation)"


def pct(v):
    return f"{100 * v:.2f}%"


def main():
    out, scenes = Path(sys.argv[1]), sys.argv[2:]
    reports = {s: json.loads((out / s / "report.json").read_text()) for s in scenes}
    tools = list(next(iter(reports.values()))["errors"])
    rows, ratios, summary = [], [], {}
    for scene, r in reports.items():
        err = r["errors"]
        t = {(x["tool"], x["step"]): x["median_s"] for x in r["timings"]}
        fold = t.get(("lightprobe", LP_FOLD))
        cv = next((v for (tool, step), v in t.items() if "Debevec" in tool and step == "in-process merge"), None)
        # The interleaved pairs where the report has them (both tools in the same machine state).
        paired = r.get("paired_merge", {}).get("median_ratio")
        ratio = paired if paired else (cv / fold if fold and cv else None)
        if ratio:
            ratios.append(ratio)
        best = {m: min(err, key=lambda n: err[n][m]) for m in METRICS}
        # The named peers (OpenCV Debevec, Luminance HDR), without the extra OpenCV Robertson.
        named = [n for n in err if not ("OpenCV" in n and "Robertson" in n)]
        best_named = {m: min(named, key=lambda n: err[n][m]) for m in METRICS}
        summary[scene] = {"best": best, "best_named": best_named, "merge_ratio": ratio,
                          "errors": {n: {m: e[m] for m in METRICS} for n, e in err.items()}}
        cells = []
        for n in tools:
            e = err.get(n)
            cells.append("" if e is None else
                         " / ".join(f"**{pct(e[m])}**" if best[m] == n else pct(e[m]) for m in METRICS))
        fl = r.get("floors") or {}
        floor = " / ".join(pct(fl["model"][m]) for m in METRICS if m in fl["model"]) if "model" in fl else ""
        eff = err[LP].get("efficiency", {}).get("model")
        summary[scene]["floor"] = fl.get("model") and {m: fl["model"][m] for m in METRICS if m in fl["model"]}
        summary[scene]["lightprobe_over_floor"] = eff
        below = [n for n, e in err.items() if "photon" in fl and e["median"] < fl["photon"]["median"]]
        summary[scene]["below_photon_floor"] = below
        sig = err[LP].get("sigma_calibration")
        summary[scene]["sigma_calibration"] = sig
        rows.append(f"| {scene} | " + " | ".join(cells) + f" | {floor} | "
                    + ("" if eff is None else f"{eff[0]:.2f} / {eff[1]:.2f}") + " | "
                    + ("" if sig is None else f"{sig['median']:.2f} / {sig['p95']:.2f}")
                    + f" | {'' if ratio is None else f'{ratio:.1f}×'} |")
    md = [f"# HDR peers over {len(scenes)} scenes (median / p95 / mean relative error; lowest in bold)", "", stamp(), "",
          "| scene | " + " | ".join(tools) + " | floor (noise model) | lightprobe / floor | lightprobe error / its σ | merge vs OpenCV Debevec |",
          "|---|" + "---:|" * (len(tools) + 4)] + rows
    wins = {m: sum(s["best"][m] == LP for s in summary.values()) for m in METRICS}
    named = {m: sum(s["best_named"][m] == LP for s in summary.values()) for m in METRICS}
    md += ["", f"- lightprobe has the lowest median in {wins['median']} of {len(scenes)} scenes, the lowest p95 "
           f"in {wins['p95']} and the lowest mean in {wins['mean']}.",
           f"- Against the named peers (OpenCV Debevec, Luminance HDR; OpenCV Robertson is an extra): lowest "
           f"median in {named['median']} of {len(scenes)}, p95 in {named['p95']}, mean in {named['mean']}."]
    if ratios:
        md.append(f"- Merge throughput against OpenCV's MergeDebevec (median of interleaved pairs per scene): "
                  f"median {statistics.median(ratios):.1f}×, range {min(ratios):.1f}–{max(ratios):.1f}× over the scenes.")
    md.append("- Floor: the error of the best linear unbiased merge of the frames (the true curve, oracle noise "
              "weights); lightprobe / floor: its error over that floor per pixel, median / p95 (1 = every bit of the "
              "frames' information used). lightprobe error / its σ: |error| over the σ of its own variance channel, "
              "over |N(0, 1)|'s, median / p95 (1 = the variance channel is an honest error bar).")
    for scene, v in summary.items():
        for n in v.get("below_photon_floor", []):
            md.append(f"- {scene}: {n}'s median is below the photon-noise (Cramér–Rao) floor, which no unbiased "
                      f"per-pixel estimate reaches: an output biased towards this scene (see {scene}/report.md).")
    md.append("- Per-scene tables (timings, error per radiance decade, the sun, the floors): `SCENE/report.md`.")
    (out / "report.md").write_text("\n".join(md) + "\n")
    (out / "report.json").write_text(json.dumps({"scenes": summary, "lowest": wins, "lowest_of_named": named}, indent=1))
    print("\n".join(md))


if __name__ == "__main__":
    main()

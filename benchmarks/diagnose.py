"""Benchmark: the discrepancy workflow on the full grid of hidden effects (prints figures).

For every effect of the library, ``--seeds`` seeds and both noise levels, a recording of
the simulated MiCaRoSi with that effect hidden (the plant has it, the robot file in the
recording does not) is diagnosed; plus ``--none`` recordings with nothing hidden and
``--pairs`` with two hidden effects.  Printed (and written to ``docs/diagnose-confusion.md``
with ``--write``):

* the confusion matrix: hidden effect (rows) against the effect ranked first (columns);
* ranked-first and top-two rates; named-first rate (the accepted effect);
* median relative parameter error per effect;
* median held-out gap shrink, overall and on the affected channel (the channel with the
  largest gap before);
* "no significant discrepancy" rate on the recordings with nothing hidden;
* both-named rate on the recordings with two hidden effects.

Run: ``python benchmarks/diagnose.py [--seeds 3] [--duration 16] [--workers 2] [--write]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from calibration.diagnose import NO_DISCREPANCY, diagnose
from calibration.diagnose_demo import demo_robot, hidden_truth, make_recording, param_error
from calibration.effects import EFFECT_NAMES

PERIOD = 0.004
PAIRS = [
    ("viscous_friction", "payload_mass"), ("coulomb_friction", "imu_bias"),
    ("stribeck_friction", "cable_elasticity"), ("drum_radius", "actuation_delay"),
    ("com_offset", "anchor_error"), ("pulley_kinematics", "viscous_friction"),
    ("payload_mass", "imu_bias"), ("cable_elasticity", "coulomb_friction"),
    ("com_offset", "actuation_delay"), ("anchor_error", "viscous_friction"),
]  # fmt: skip


def run_case(case: tuple[str, tuple[str, ...], int, str, float]) -> dict[str, Any]:
    """One dataset: (label, hidden effects, seed, noise, duration) -> summary."""
    label, names, seed, noise, duration = case
    robot = demo_robot(PERIOD)
    effects: dict[str, Any] = {}
    truth: dict[str, Any] = {}
    for n in names:
        eff, tr = hidden_truth(n, robot, seed=seed)
        for key, val in eff.items():
            effects.setdefault(key, {}).update(val)
        truth[n] = tr
    t0 = time.perf_counter()
    rec = make_recording(effects, duration=duration, control_period=PERIOD, noise=noise, seed=seed)
    t1 = time.perf_counter()
    dg = diagnose(rec, workers=1)
    t2 = time.perf_counter()
    ranked = [r["name"] for r in dg.ranking]
    named = [e["name"] for e in dg.effects]
    chans = [k for k in dg.gap_before if k != "overall"]
    worst = max(chans, key=lambda k: dg.gap_before[k] / max(_floor(dg, k), 1e-300))
    out: dict[str, Any] = {
        "label": label, "hidden": list(names), "seed": seed, "noise": noise, "ranked": ranked, "named": named,
        "verdict": dg.verdict,
        "shrink_overall": 1 - dg.gap_after["overall"] / max(dg.gap_before["overall"], 1e-300),
        "shrink_affected": 1 - dg.gap_after[worst] / max(dg.gap_before[worst], 1e-300),
        "affected": worst, "gen_s": t1 - t0, "diag_s": t2 - t1,
    }  # fmt: skip
    if len(names) == 1 and named and named[0] == names[0]:
        out["param_error"] = param_error(truth[names[0]], dg.effects[0]["params"])
    elif len(names) == 1:
        out["param_error"] = float("nan")
    return out


def _floor(dg: Any, channel: str) -> float:
    for g in dg.before.groups:
        names = dg.before.channel_names(g)
        if channel in names:
            return float(dg.before.floor[g][names.index(channel)])
    return float("nan")


def summarise(results: list[dict[str, Any]]) -> str:
    """The Markdown summary (confusion matrix and figures)."""
    singles = [r for r in results if r["label"] == "single"]
    cols = list(EFFECT_NAMES) + ["(none)"]
    conf = {h: dict.fromkeys(cols, 0) for h in EFFECT_NAMES}
    for r in singles:
        first = r["named"][0] if r["named"] else "(none)"
        conf[r["hidden"][0]][first if first in cols else "(none)"] += 1
    short = {n: "".join(w[0] for w in n.split("_")) for n in EFFECT_NAMES}
    short["(none)"] = "none"
    lines = ["### Confusion matrix: hidden effect (rows) vs. effect named first (columns)", ""]
    lines.append("| hidden \\ named | " + " | ".join(short[c] for c in cols) + " |")
    lines.append("|---" * (len(cols) + 1) + "|")
    for h in EFFECT_NAMES:
        lines.append(f"| {h} | " + " | ".join(str(conf[h][c]) if conf[h][c] else "." for c in cols) + " |")
    lines += [
        "",
        "Column keys: " + ", ".join(f"{short[n]} = {n}" for n in EFFECT_NAMES) + "; none = nothing named.",
        "",
    ]
    rank1 = np.mean([r["ranked"][0] == r["hidden"][0] for r in singles])
    top2 = np.mean([r["hidden"][0] in r["ranked"][:2] for r in singles])
    named1 = np.mean([bool(r["named"]) and r["named"][0] == r["hidden"][0] for r in singles])
    lines += ["| figure | value | required |", "|---|---|---|"]
    lines.append(f"| hidden effect ranked first | {rank1:.1%} ({len(singles)} datasets) | >= 90 % |")
    lines.append(f"| hidden effect in the top two | {top2:.1%} | >= 97 % |")
    lines.append(f"| hidden effect named first (accepted) | {named1:.1%} | |")
    so = np.median([r["shrink_overall"] for r in singles])
    sa = np.median([r["shrink_affected"] for r in singles])
    lines.append(f"| median held-out gap shrink, overall | {so:.1%} | >= 60 % |")
    lines.append(f"| median held-out gap shrink, affected channel | {sa:.1%} | >= 80 % |")
    pe = [r["param_error"] for r in singles if np.isfinite(r.get("param_error", np.nan))]
    lines.append(f"| median relative parameter error (all effects) | {np.median(pe):.1%} | <= 10 % |")
    nones = [r for r in results if r["label"] == "none"]
    if nones:
        ok = sum(r["verdict"] == NO_DISCREPANCY for r in nones)
        lines.append(f'| no hidden effect: "{NO_DISCREPANCY}" | {ok} of {len(nones)} | >= 9 of 10 |')
    pairs = [r for r in results if r["label"] == "pair"]
    if pairs:
        ok = sum(set(r["hidden"]) <= set(r["named"]) for r in pairs)
        lines.append(f"| two hidden effects: both named | {ok} of {len(pairs)} | >= 7 of 10 |")
    lines += ["", "### Per effect", "", "| effect | ranked first | top two | median param. error | "
              "median shrink overall | median shrink affected |", "|---|---|---|---|---|---|"]  # fmt: skip
    for h in EFFECT_NAMES:
        rs = [r for r in singles if r["hidden"][0] == h]
        if not rs:
            continue
        pe_h = [r["param_error"] for r in rs if np.isfinite(r.get("param_error", np.nan))]
        lines.append(
            f"| {h} | {np.mean([r['ranked'][0] == h for r in rs]):.0%} | "
            f"{np.mean([h in r['ranked'][:2] for r in rs]):.0%} | "
            f"{(np.median(pe_h) if pe_h else float('nan')):.1%} | "
            f"{np.median([r['shrink_overall'] for r in rs]):.0%} | "
            f"{np.median([r['shrink_affected'] for r in rs]):.0%} |"
        )
    if pairs:
        lines += ["", "### Two hidden effects", "", "| hidden | named |", "|---|---|"]
        lines += [f"| {', '.join(r['hidden'])} | {', '.join(r['named']) or '-'} |" for r in pairs]
    if nones:
        lines += ["", "### Nothing hidden", "", "| seed | noise | verdict |", "|---|---|---|"]
        lines += [f"| {r['seed']} | {r['noise']} | {r['verdict']} |" for r in nones]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3, help="seeds per effect and noise level")
    ap.add_argument("--duration", type=float, default=16.0, help="recording length, s")
    ap.add_argument("--none", type=int, default=10, help="datasets with nothing hidden")
    ap.add_argument("--pairs", type=int, default=10, help="datasets with two hidden effects (<= 10)")
    ap.add_argument("--workers", type=int, default=2, help="processes")
    ap.add_argument("--write", action="store_true", help="write docs/diagnose-confusion.md")
    args = ap.parse_args(argv)
    cases: list[tuple[str, tuple[str, ...], int, str, float]] = []
    for name in EFFECT_NAMES:
        for seed in range(args.seeds):
            for noise in ("low", "high"):
                cases.append(("single", (name,), seed, noise, args.duration))
    for k in range(args.none):
        cases.append(("none", (), 100 + k, ("low", "high")[k % 2], args.duration))
    for k, pair in enumerate(PAIRS[: args.pairs]):
        cases.append(("pair", pair, 200 + k, ("low", "high")[k % 2], args.duration))
    t0 = time.perf_counter()
    results: list[dict[str, Any]] = []
    with ProcessPoolExecutor(max_workers=args.workers) as ex:
        for k, res in enumerate(ex.map(run_case, cases)):
            results.append(res)
            hidden = ",".join(res["hidden"]) or "-"
            print(f"[{k + 1}/{len(cases)}] {res['label']} {hidden} seed {res['seed']} "
                  f"{res['noise']}: ranked {res['ranked'][:2]}, named {res['named']}, "
                  f"shrink {res['shrink_overall']:.0%}/{res['shrink_affected']:.0%} "
                  f"({res['gen_s']:.1f} + {res['diag_s']:.1f} s)", flush=True)  # fmt: skip
    elapsed = time.perf_counter() - t0
    text = summarise(results)
    print()
    print(text)
    print(f"{len(cases)} datasets in {elapsed:.0f} s")
    if args.write:
        head = (
            "# `cdpr diagnose`: confusion matrix on hidden effects\n\n"
            "Written by `python benchmarks/diagnose.py --write` "
            f"(seeds {args.seeds} per effect and noise level, {args.duration:g} s recordings at "
            f"{1 / PERIOD:g} Hz of the simulated MiCaRoSi; {len(cases)} datasets, "
            f"{elapsed:.0f} s on 2 cores).\n"
            "Each recording hides effects in the plant that the robot file of the recording lacks; see "
            "[diagnose.md](diagnose.md) for the workflow and the definitions of the figures.\n\n"
        )
        path = Path(__file__).resolve().parents[1] / "docs" / "diagnose-confusion.md"
        path.write_text(head + text)
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

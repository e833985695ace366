"""Localisation and reporting for the discrepancy workflow (:mod:`calibration.diagnose`).

:func:`localise` says *where* the residuals of a replay (:class:`calibration.replay.ReplayData`)
disagree with the model:

* per channel, the residual RMS against its white-noise floor;
* in time: RMS in windows of about 1 s and change points of the squared residual
  (binary segmentation of its mean);
* in frequency: the Welch spectrum (where the power is) and the magnitude-squared
  coherence between inputs (motor speed, its sign, cable tension, acceleration, torque
  command) and the residual;
* by operating condition: near velocity reversals, at high and low speed, tension,
  acceleration, and platform height and tilt;
* whiteness (Ljung--Box over 20 lags) and input--residual cross-correlation
  (largest normalised value over +-20 lags against the 95 % band ``1.96/sqrt(N)``);

and writes it as sentences a person reads ("cable 3 torque residual jumps at every
velocity reversal").  :func:`write_report` writes ``report.md``, ``report.html``,
the figures and ``robot.yaml``.
"""

from __future__ import annotations

import html
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
from scipy import signal, stats

from calibration.replay import ReplayData
from cdpr.types import FloatArray

if TYPE_CHECKING:
    from calibration.diagnose import Diagnosis

__all__ = ["localise", "write_report", "ljung_box", "change_points"]


def ljung_box(x: FloatArray, lags: int = 20) -> tuple[float, float]:
    """Ljung--Box statistic and p-value of the series ``x`` over ``lags`` lags."""
    x = np.asarray(x, dtype=float) - float(np.mean(x))
    n = x.size
    v = float(x @ x)
    if v <= 0 or n <= lags + 1:
        return 0.0, 1.0
    q = 0.0
    for k in range(1, lags + 1):
        rho = float(x[:-k] @ x[k:]) / v
        q += rho * rho / (n - k)
    q *= n * (n + 2)
    return q, float(stats.chi2.sf(q, lags))


def change_points(e: FloatArray, min_size: int, max_points: int = 4, threshold: float = 2.0) -> list[int]:
    """Change points of the mean of ``e`` (N,) by binary segmentation: split where the two
    means differ by more than ``threshold`` times (ratio of the larger to the smaller)."""
    out: list[int] = []

    def split(a: int, b: int, depth: int) -> None:
        if depth >= max_points or b - a < 2 * min_size:
            return
        seg = e[a:b]
        c = np.cumsum(seg)
        tot = c[-1]
        ks = np.arange(min_size, b - a - min_size)
        if ks.size == 0:
            return
        m1 = c[ks - 1] / ks
        m2 = (tot - c[ks - 1]) / (b - a - ks)
        score = ks * (b - a - ks) * (m1 - m2) ** 2
        j = int(np.argmax(score))
        k = int(ks[j])
        r = max(m1[j], m2[j]) / max(min(m1[j], m2[j]), 1e-300)
        if r < threshold:
            return
        out.append(a + k)
        split(a, a + k, depth + 1)
        split(a + k, b, depth + 1)

    split(0, e.size, 0)
    return sorted(out)


def _reversal_mask(w: FloatArray, dt: float, span: float = 0.1) -> npt.NDArray[np.bool_]:
    """Samples within ``span`` s of a sign change of ``w`` (N,)."""
    s = np.sign(w)
    ch = np.nonzero(s[1:] * s[:-1] < 0)[0]
    mk = np.zeros(w.size, dtype=bool)
    h = max(1, int(round(span / dt)))
    for k in ch:
        mk[max(0, k - h) : k + h + 1] = True
    return mk


def _ratio(r2: FloatArray, mk: npt.NDArray[np.bool_]) -> float:
    if mk.sum() < 10 or (~mk).sum() < 10:
        return 1.0
    return math.sqrt(float(np.mean(r2[mk])) / max(float(np.mean(r2[~mk])), 1e-300))


def localise(d: ReplayData) -> dict[str, Any]:
    """Where the residuals of ``d`` disagree with the model: tables and sentences."""
    fs = 1.0 / d.dt
    n = d.t.size
    channels: list[dict[str, Any]] = []
    win = max(4, int(round(1.0 / d.dt)))
    windows: dict[str, FloatArray] = {}
    speed = np.abs(d.omega_m)
    acc = np.linalg.norm(d.accel[:, :3], axis=1)
    tilt = np.linalg.norm(d.pose[:, 3:5], axis=1)
    z = d.pose[:, 2]
    for g in d.groups:
        r = d.residuals[g]
        fl = d.floor[g]
        rn = r / fl
        nw = n // win
        windows[g] = (
            np.sqrt(np.mean(rn[: nw * win].reshape(nw, win, -1) ** 2, axis=(1, 2))) if nw else np.zeros(0)
        )
        for c, cname in enumerate(d.channel_names(g)):
            x = rn[:, c]
            rms = float(np.sqrt(np.mean(r[:, c] ** 2)))
            info: dict[str, Any] = {"group": g, "channel": cname, "rms": rms, "floor": float(fl[c]),
                                    "ratio": float(rms / fl[c])}  # fmt: skip
            info["mean_fraction"] = float(abs(np.mean(r[:, c])) / max(rms, 1e-300))
            x2 = x**2
            cp = change_points(x2, max(8, win))
            info["change_points_s"] = [float(d.t[k]) for k in cp]
            f, P = signal.welch(x, fs=fs, nperseg=min(n, max(64, int(8 * fs))))
            info["peak_hz"] = float(f[int(np.argmax(P[1:])) + 1]) if P.size > 1 else 0.0
            info["power_below_1hz"] = float(P[f <= 1.0].sum() / max(P.sum(), 1e-300))
            axis = c if g in ("torque", "length", "command") and c < d.omega_m.shape[1] else None
            inputs: dict[str, FloatArray] = {"acceleration": acc}
            if axis is not None:
                inputs["motor speed"] = d.omega_m[:, axis]
                inputs["sign of speed"] = np.sign(d.omega_m[:, axis])
                inputs["tension"] = d.tension[:, axis]
            coh = {}
            xcorr = {}
            for iname, u in inputs.items():
                if np.std(u) <= 0:
                    continue
                fc, C = signal.coherence(u, x, fs=fs, nperseg=min(n, max(64, int(4 * fs))))
                coh[iname] = (
                    float(np.mean(C[(fc > 0) & (fc <= 5.0)])) if np.any((fc > 0) & (fc <= 5.0)) else 0.0
                )
                uu = (u - u.mean()) / np.std(u)
                xx = (x - x.mean()) / max(np.std(x), 1e-300)
                lags = range(-20, 21)
                cc = [
                    float(np.mean(uu[max(0, -k) : n - max(0, k)] * xx[max(0, k) : n - max(0, -k)]))
                    for k in lags
                ]
                xcorr[iname] = float(max(cc, key=abs))
            info["coherence"] = coh
            info["xcorr"] = xcorr
            info["xcorr_band"] = 1.96 / math.sqrt(n)
            q, p = ljung_box(x)
            info["ljung_box_q"], info["ljung_box_p"] = q, p
            cond = {}
            if axis is not None:
                sp = speed[:, axis]
                cond["near velocity reversals"] = _ratio(x2, _reversal_mask(d.omega_m[:, axis], d.dt))
                cond["at high speed"] = _ratio(x2, sp > np.quantile(sp, 0.75))
                cond["at low speed"] = _ratio(x2, sp < np.quantile(sp, 0.25))
                f_ax = d.tension[:, axis]
                cond["at high tension"] = _ratio(x2, f_ax > np.quantile(f_ax, 0.75))
            cond["at high acceleration"] = _ratio(x2, acc > np.quantile(acc, 0.75))
            cond["with the platform high"] = _ratio(x2, z > np.quantile(z, 0.75))
            cond["with the platform low"] = _ratio(x2, z < np.quantile(z, 0.25))
            cond["with the platform tilted"] = _ratio(x2, tilt > np.quantile(tilt, 0.75))
            info["conditions"] = cond
            channels.append(info)
    sentences = _sentences(channels)
    return {"channels": channels, "windows": windows, "window_s": win * d.dt, "sentences": sentences}


def _sentences(channels: list[dict[str, Any]]) -> list[str]:
    out: list[str] = []
    hot = sorted((c for c in channels if c["ratio"] > 3.0), key=lambda c: -c["ratio"])
    if not hot:
        return ["every residual channel stays within 3x its noise floor: the model and the recording agree "
                "to the measurement noise"]  # fmt: skip
    by_group: dict[str, list[dict[str, Any]]] = {}
    for c in hot:
        by_group.setdefault(c["group"], []).append(c)
    for cs in by_group.values():
        lead = cs[0]
        names = [c["channel"] for c in cs[:3]]
        more = f" (and {len(cs) - 3} more)" if len(cs) > 3 else ""
        s = f"{', '.join(names)}{more} residual is {lead['ratio']:.1f}x its noise floor"
        details = []
        cond = lead["conditions"]
        if cond:
            k, v = max(cond.items(), key=lambda kv: kv[1])
            if v > 1.5:
                if k == "near velocity reversals":
                    details.append(
                        f"it jumps at every velocity reversal ({v:.1f}x larger within 0.1 s of one)"
                    )
                else:
                    details.append(f"it is {v:.1f}x larger {k}")
        if lead["mean_fraction"] > 0.8:
            details.append("it is mostly a constant offset")
        xc = lead["xcorr"]
        if xc:
            k, v = max(xc.items(), key=lambda kv: abs(kv[1]))
            if k == "sign of speed" and abs(v) > 0.5:
                details.append(
                    f"it jumps at every velocity reversal, flipping sign with the motor speed "
                    f"(cross-correlation with the sign of the speed {v:+.2f})"
                )
            elif abs(v) > max(0.3, 3 * lead["xcorr_band"]):
                details.append(f"it follows the {k} (cross-correlation {v:+.2f})")
        if lead["change_points_s"]:
            details.append(
                "its level changes at t = "
                + ", ".join(f"{t:.1f}" for t in lead["change_points_s"][:3])
                + " s"
            )
        if lead["power_below_1hz"] > 0.7:
            details.append("its power is below 1 Hz (slow, systematic)")
        elif lead["ljung_box_p"] < 1e-3:
            details.append(f"it is not white (peak near {lead['peak_hz']:.1f} Hz)")
        if details:
            s += ": " + "; ".join(details)
        out.append(s)
    return out


# ======================================================================================
# report
# ======================================================================================
def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def _figures(diag: Diagnosis, out: Path) -> list[tuple[str, str]]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs: list[tuple[str, str]] = []
    d0, d1 = diag.before, diag.after
    mk0 = np.isin(d0.segment, diag.test_segments)
    mk1 = np.isin(d1.segment, diag.test_segments)
    groups = d0.groups
    fig, axes = plt.subplots(len(groups), 1, figsize=(10, 2.4 * len(groups)), sharex=True, squeeze=False)
    for ax, g in zip(axes[:, 0], groups, strict=True):
        fl = d0.floor[g]
        r0 = d0.residuals[g] / fl
        c = int(np.argmax(np.sqrt(np.mean(r0**2, axis=0))))
        t0 = np.where(mk0, d0.t, np.nan)
        ax.plot(t0, r0[:, c], lw=0.8, label="before (nominal model)")
        if g in d1.residuals:
            r1 = d1.residuals[g] / fl
            ax.plot(np.where(mk1, d1.t, np.nan), r1[:, c], lw=0.8, label="after (fitted effects)")
        ax.set_ylabel(f"{d0.channel_names(g)[c]}\n/ noise floor")
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("time [s] (held-out segments)")
    fig.suptitle("residuals before and after, normalised by the noise floor")
    fig.tight_layout()
    fig.savefig(out / "residuals.png", dpi=100)
    plt.close(fig)
    figs.append(("residuals.png", "held-out residuals before and after"))

    loc = diag.localisation
    fig, ax = plt.subplots(2, 1, figsize=(10, 6))
    for g, w in loc["windows"].items():
        ax[0].semilogy(np.arange(w.size) * loc["window_s"], np.maximum(w, 1e-3), label=g)
    ax[0].axhline(1.0, color="k", ls=":", lw=1)
    ax[0].set_ylabel("windowed RMS / floor")
    ax[0].set_xlabel("time [s]")
    ax[0].legend(fontsize=8)
    ch = loc["channels"]
    ratios = [c["ratio"] for c in ch]
    ax[1].bar(range(len(ch)), ratios)
    ax[1].set_yscale("log")
    ax[1].axhline(3.0, color="r", ls="--", lw=1, label="3x floor")
    ax[1].set_xticks(range(len(ch)))
    ax[1].set_xticklabels([c["channel"] for c in ch], rotation=90, fontsize=6)
    ax[1].set_ylabel("RMS / noise floor")
    ax[1].legend(fontsize=8)
    fig.suptitle("where: in time and per channel")
    fig.tight_layout()
    fig.savefig(out / "where.png", dpi=100)
    plt.close(fig)
    figs.append(("where.png", "where the residuals are"))

    rk = diag.ranking
    fig, ax = plt.subplots(figsize=(8, 4))
    gains = [max(r["held_out_rel_gain"], 1e-4) for r in rk]
    accepted = {e["name"] for e in diag.effects}
    ax.barh(range(len(rk)), gains, color=["tab:green" if r["name"] in accepted else "tab:gray" for r in rk])
    ax.set_yticks(range(len(rk)))
    ax.set_yticklabels([r["name"] for r in rk])
    ax.invert_yaxis()
    ax.set_xscale("log")
    ax.set_xlabel("held-out relative reduction of the squared residual (touched groups)")
    ax.set_title("candidate ranking (green: named)")
    fig.tight_layout()
    fig.savefig(out / "ranking.png", dpi=100)
    plt.close(fig)
    figs.append(("ranking.png", "candidate ranking"))
    return figs


def write_robot_yaml(diag: Diagnosis, path: Path) -> None:
    """The fitted robot file, with the fitted effects and their 95 % intervals as comments."""
    import yaml

    lines = ["# robot file written by cdpr diagnose", f"# verdict: {diag.verdict}"]
    for e in diag.effects:
        lines.append(f"# {e['name']}: {json.dumps(e['params'])}")
        lines.append(f"#   95% CI [low, high]: {json.dumps(e['ci95'])}")
    body = yaml.safe_dump(diag.fitted_robot.model_dump(mode="json"), sort_keys=False)
    path.write_text("\n".join(lines) + "\n" + body)


def write_report(diag: Diagnosis, out: Path) -> Path:
    """Write ``report.md``, ``report.html``, figures and ``robot.yaml`` into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    figs = _figures(diag, out)
    write_robot_yaml(diag, out / "robot.yaml")
    md = [f"# cdpr diagnose: {diag.robot.name}", "", f"**Verdict: {diag.verdict}.**", "", "## Where", ""]
    md += [f"- {s}" for s in diag.where]
    md += ["", "## Named effects", ""]
    if diag.effects:
        md += [
            "| effect | parameters | 95 % CI [low, high] | held-out gain | LR p | bootstrap |",
            "|---|---|---|---|---|---|",
        ]
        for e in diag.effects:
            ev = e["evidence"]
            md.append(
                f"| `{e['name']}` | {_fmt(e['params'])} | {_fmt(e['ci95'])} | "
                f"{ev['held_out_rel_gain']:.1%} | "
                f"{ev['p_value']:.2g} | {ev['bootstrap_inclusion']:.0%} |"
            )
    else:
        md.append("None: no candidate explains the residuals significantly better on the held-out segments.")
    md += ["", "## Candidate ranking", "",
           "| rank | effect | held-out gain (abs) | held-out gain (rel) | LR | ΔBIC |",
           "|---|---|---|---|---|---|"]  # fmt: skip
    for k, r in enumerate(diag.ranking, 1):
        md.append(f"| {k} | `{r['name']}` | {r['held_out_gain']:.4g} | {r['held_out_rel_gain']:.1%} | "
                  f"{r['lr']:.4g} | "
                  f"{r['delta_bic']:.4g} |")  # fmt: skip
    md += [
        "",
        "## Gap on the held-out segments",
        "",
        "Gap: the residual RMS in excess of the channel's noise floor, SI units (overall: RMS over the "
        "channels of gap / floor). RMS: the plain residual RMS.",
        "",
        "| channel | gap before | gap after | shrink | RMS before | RMS after |",
        "|---|---|---|---|---|---|",
    ]
    for ch, v in diag.gap_before.items():
        a = diag.gap_after.get(ch, float("nan"))
        rb, ra = diag.rms_before.get(ch, float("nan")), diag.rms_after.get(ch, float("nan"))
        md.append(f"| {ch} | {v:.4g} | {a:.4g} | {1 - a / v if v > 0 else 0:.0%} | {rb:.4g} | {ra:.4g} |")
    md += ["", "## Figures", ""]
    md += [f"![{cap}]({name})" for name, cap in figs]
    md += ["", "## Timings", "", "| step | s |", "|---|---|"]
    md += [f"| {k} | {v:.2f} |" for k, v in diag.timings.items()]
    md += ["", "The fitted robot file is `robot.yaml` in this directory."]
    text = "\n".join(md) + "\n"
    (out / "report.md").write_text(text)
    (out / "report.html").write_text(_html(text, diag.robot.name))
    return out / "report.md"


def _html(md: str, title: str) -> str:
    """A small Markdown-to-HTML conversion for the report's headings, lists, tables, images."""
    body: list[str] = []
    in_table = False
    in_list = False
    for line in md.splitlines():
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if set("".join(cells)) <= set("-"):
                continue
            if not in_table:
                body.append("<table>")
                in_table = True
            body.append("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in cells) + "</tr>")
            continue
        if in_table:
            body.append("</table>")
            in_table = False
        if line.startswith("- "):
            if not in_list:
                body.append("<ul>")
                in_list = True
            body.append(f"<li>{_inline(line[2:])}</li>")
            continue
        if in_list:
            body.append("</ul>")
            in_list = False
        if line.startswith("#"):
            level = len(line) - len(line.lstrip("#"))
            body.append(f"<h{level}>{_inline(line.lstrip('#').strip())}</h{level}>")
        elif line.startswith("!["):
            cap = line[2 : line.index("]")]
            src = line[line.index("(") + 1 : -1]
            body.append(f'<figure><img src="{html.escape(src)}" alt="{html.escape(cap)}"><figcaption>'
                        f"{html.escape(cap)}</figcaption></figure>")  # fmt: skip
        elif line.strip():
            body.append(f"<p>{_inline(line)}</p>")
    if in_table:
        body.append("</table>")
    if in_list:
        body.append("</ul>")
    style = (
        "body{font-family:sans-serif;max-width:60em;margin:auto}td{border:1px solid #ccc;padding:2px 6px}"
        "table{border-collapse:collapse}img{max-width:100%}"
    )
    head = (
        f"<!doctype html><html><head><meta charset='utf-8'><title>cdpr diagnose: {html.escape(title)}</title>"
    )
    return (head +
            f"<style>{style}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")  # fmt: skip


def _inline(s: str) -> str:
    t = html.escape(s)
    parts = t.split("**")
    t = "".join(f"<b>{p}</b>" if k % 2 else p for k, p in enumerate(parts))
    parts = t.split("`")
    return "".join(f"<code>{p}</code>" if k % 2 else p for k, p in enumerate(parts))

"""A campaign's results table -> statistics, ``campaign.md``/``campaign.json``, PNGs, JUnit XML.

The statistics are pure functions of the rows (:mod:`emulator.campaign_run`):

* :func:`roc`: FDI ROC per fault kind and size, detection probability against
  false-alarm probability as the threshold varies, from each run's residual
  level maxima (healthy window, and fault window before the switch);
* :func:`detection_latency`: per fault kind, the detection delays at the
  preset's threshold (median, p95, max) and the runs that were missed;
* :func:`smallest_detectable`: per fault kind, the smallest size detected in
  >= 95 % of its runs with no false alarm, at the preset's threshold and at
  the lowest threshold with no false alarm in the whole campaign;
* :func:`envelopes`: KPI range over each uncertainty axis, worst runs first;
* :func:`pass_rates`: runs passed per preset and per requirement;
* μ against the campaign: K1's RP μ promise beside the worst weighted gain
  the runs measured (:func:`emulator.campaign_mu.mu_summary`).

Probabilities are per run: a run is one trial of its healthy window (t >= 0
before the fault, the whole run when healthy) and one trial of its fault.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any, Sequence

import numpy as np

__all__ = ["roc", "detection_latency", "smallest_detectable", "envelopes", "pass_rates",
           "write_outputs", "write_junit", "severity", "proportion_ci", "ENVELOPE_KPIS",
           "DETECTION_RATE", "CONFIDENCE"]

#: detection probability a fault size must reach to count as detectable
DETECTION_RATE = 0.95

#: confidence level of the intervals on the detection probabilities
CONFIDENCE = 0.95

#: KPIs whose envelope is drawn over each uncertainty axis: label -> (unit, how to get it)
ENVELOPE_KPIS = {
    "load dip": ("rpm", lambda r: r.get("kpi.load_step.dip_rpm")),
    "steady error": ("rpm", lambda r: _max_abs(r, "kpi.steady_state[", ".mean_error_rpm")),
    "speed ripple": ("rpm", lambda r: _max_abs(r, "kpi.phases[", ".speed_std_rpm")),
    "switch bump": ("N·m", lambda r: _abs(r.get("kpi.switch.bump_nm"))),
}


def proportion_ci(k: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float] | None:
    """Clopper-Pearson (exact) interval of a probability from k successes in n runs.

    With the few runs a campaign has per fault size (5 in paper-robustness),
    a bare fraction says little: 5 of 5 detected is compatible with a
    detection probability of 0.48 at 95 % confidence. The exact interval
    covers at least *confidence* for every true probability (the Wilson
    interval can cover less at small n).
    """
    if n <= 0:
        return None
    from scipy.stats import beta

    a = 1.0 - confidence
    lo = 0.0 if k == 0 else float(beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1 - a / 2, k + 1, n - k))
    return lo, hi


def severity(kind: str, size: float | None) -> float:
    """How far a fault size is from no fault (gain: |factor - 1|, else |size|)."""
    if size is None:
        return math.inf if kind == "stuck" else 0.0
    return abs(size - 1.0) if kind == "gain" else abs(size)


def roc(rows: Sequence[dict], preset: str) -> dict[tuple[str, float | None], dict]:
    """ROC curves of one preset: (kind, size) -> {thresholds, p_false_alarm, p_detect, n}.

    The thresholds are every level the campaign recorded (plus +inf), so the
    curve is exact at each step for thresholds up to the preset's (see
    :func:`emulator.campaign_run.residual_statistics` above it).
    """
    mine = [r for r in rows if r.get("preset") == preset and r.get("status") != "error"]
    healthy = np.array([r["fdi.level_max_healthy"] for r in mine
                        if r.get("fdi.level_max_healthy") is not None], dtype=float)
    faulty: dict[tuple[str, float | None], list[float]] = {}
    for r in mine:
        if r.get("fault.kind", "none") != "none":
            level = r.get("fdi.level_max_fault")
            faulty.setdefault((r["fault.kind"], r.get("fault.size")), []).append(
                -math.inf if level is None else float(level))
    levels = np.concatenate([healthy] + [np.array(v) for v in faulty.values()] or [np.zeros(0)])
    levels = levels[np.isfinite(levels)]
    h = np.unique(np.concatenate([levels, [math.inf]]))
    pfa = (healthy[None, :] >= h[:, None]).mean(axis=1) if len(healthy) else np.zeros(len(h))
    out = {}
    for key, vals in sorted(faulty.items(), key=lambda kv: (kv[0][0], severity(*kv[0]))):
        v = np.array(vals)
        out[key] = {"thresholds": h, "p_false_alarm": pfa,
                    "p_detect": (v[None, :] >= h[:, None]).mean(axis=1), "n": len(v),
                    "n_healthy_windows": len(healthy)}
    return out


def detection_latency(rows: Sequence[dict], preset: str) -> dict[str, dict]:
    """Per fault kind: detection delays (s) at the preset's threshold, and the misses."""
    out: dict[str, dict] = {}
    for r in rows:
        if r.get("preset") != preset or r.get("fault.kind", "none") == "none" \
                or r.get("status") == "error":
            continue
        d = out.setdefault(r["fault.kind"], {"delays": [], "missed": 0})
        delay = r.get("kpi.detection.detection_delay_s")
        if delay is None:
            d["missed"] += 1
        else:
            d["delays"].append(float(delay))
    for d in out.values():
        x = np.array(d["delays"])
        d.update(n=len(x) + d["missed"],
                 median=float(np.median(x)) if len(x) else None,
                 p95=float(np.quantile(x, 0.95)) if len(x) else None,
                 max=float(np.max(x)) if len(x) else None)
    return out


def smallest_detectable(rows: Sequence[dict], preset: str) -> dict[str, dict]:
    """Per fault kind, the smallest size with >= 95 % detection and no false alarm.

    ``at_preset``: with the preset's threshold, as the runs went (an alarm
    after the onset; no alarm before it in these runs nor in any healthy run
    of the preset). ``at_best``: with the lowest threshold that raises no
    false alarm anywhere in the preset's runs (just above the largest healthy
    level), from the recorded levels.
    """
    mine = [r for r in rows if r.get("preset") == preset and r.get("status") != "error"]
    healthy_false = any((r.get("kpi.detection.false_alarms") or 0) > 0 for r in mine
                        if r.get("fault.kind") == "none")
    hmax = max((r["fdi.level_max_healthy"] for r in mine
                if r.get("fdi.level_max_healthy") is not None), default=None)
    by: dict[str, dict[float | None, list[dict]]] = {}
    for r in mine:
        if r.get("fault.kind", "none") != "none":
            by.setdefault(r["fault.kind"], {}).setdefault(r.get("fault.size"), []).append(r)
    out = {}
    for kind, sizes in by.items():
        at_preset = at_best = None
        table = []
        for size in sorted(sizes, key=lambda s: severity(kind, s)):
            runs = sizes[size]
            hits = [r.get("kpi.detection.detection_delay_s") is not None for r in runs]
            det = np.mean(hits)
            fa = healthy_false or any((r.get("kpi.detection.false_alarms") or 0) > 0 for r in runs)
            best = (np.mean([(r.get("fdi.level_max_fault") or -math.inf) > hmax for r in runs])
                    if hmax is not None else None)
            table.append({"size": size, "runs": len(runs), "detected": float(det),
                          "detected_n": int(sum(hits)),
                          "detected_ci": proportion_ci(int(sum(hits)), len(runs)),
                          "false_alarm": bool(fa), "detected_at_best": best})
            if at_preset is None and det >= DETECTION_RATE and not fa:
                at_preset = size
            if at_best is None and best is not None and best >= DETECTION_RATE:
                at_best = size
        out[kind] = {"at_preset": at_preset, "at_best": at_best, "best_threshold": hmax,
                     "sizes": table}
    return out


def envelopes(rows: Sequence[dict], axes: Sequence[str], worst: int = 3) -> dict[str, dict]:
    """Per uncertainty axis and KPI: range and the worst runs (largest value first)."""
    out: dict[str, dict] = {}
    ok = [r for r in rows if r.get("status") != "error"]
    for axis in axes:
        col = f"axis.{axis}"
        per_kpi = {}
        for label, (unit, get) in ENVELOPE_KPIS.items():
            pts = [(r[col], get(r), r) for r in ok
                   if isinstance(r.get(col), (int, float)) and get(r) is not None]
            if not pts:
                continue
            vals = np.array([p[1] for p in pts], dtype=float)
            top = sorted(pts, key=lambda p: -p[1])[:worst]
            per_kpi[label] = {"unit": unit, "min": float(vals.min()), "max": float(vals.max()),
                              "worst": [{"key": p[2]["key"], "preset": p[2]["preset"],
                                         "axis_value": p[0], "value": p[1]} for p in top],
                              "points": [(float(p[0]), float(p[1]), p[2]["preset"]) for p in pts]}
        if per_kpi:
            out[axis] = per_kpi
    return out


def pass_rates(rows: Sequence[dict], presets: Sequence[str]) -> dict[str, dict]:
    """Per preset: runs, passed, errors, and the pass rate of each requirement."""
    out = {}
    for p in presets:
        mine = [r for r in rows if r.get("preset") == p]
        reqs = sorted({k for r in mine for k in r if k.startswith("verdict.")})
        out[p] = {
            "runs": len(mine), "passed": sum(1 for r in mine if r.get("passed")),
            "errors": sum(1 for r in mine if r.get("status") == "error"),
            "incomplete": sum(1 for r in mine if r.get("status") == "incomplete"),
            "requirements": {k[len("verdict."):]: _rate([r.get(k) for r in mine]) for k in reqs},
        }
    return out


# ------------------------------------------------------------------ files


def write_outputs(campaign: Any, table: Any, out: Path) -> str:
    """Write campaign.json, campaign.md and the PNGs; return the short summary text."""
    from emulator.campaign import reproduce_command

    out = Path(out)
    rows = table.to_pylist() if table.num_rows else []
    presets = list(campaign.presets)
    numeric_axes = [p for p in campaign.axis_paths
                    if any(isinstance(r.get(f"axis.{p}"), (int, float))
                           and not isinstance(r.get(f"axis.{p}"), bool) for r in rows)
                    and len({r.get(f"axis.{p}") for r in rows}) > 1]
    summary: dict[str, Any] = {"campaign": campaign.name, "runs": len(campaign.runs),
                               "rows": len(rows), "pass_rates": pass_rates(rows, presets),
                               "presets": {}}
    plots = []
    for p in presets:
        curves = roc(rows, p)
        summary["presets"][p] = {
            "threshold": next((r.get("fdi.threshold") for r in rows if r.get("preset") == p
                               and r.get("fdi.threshold") is not None), None),
            "latency": detection_latency(rows, p),
            "smallest_detectable": smallest_detectable(rows, p),
            "roc_auc": {f"{k} {_num(s)}": _auc(c) for (k, s), c in curves.items()},
        }
        if curves and _plot_roc(out / f"roc-{p}.png", curves, summary["presets"][p]["threshold"], p):
            plots.append(f"roc-{p}.png")
    if any(summary["presets"][p]["latency"] for p in presets) and _plot_latency(
            out / "latency.png", {p: summary["presets"][p]["latency"] for p in presets}):
        plots.append("latency.png")
    env = envelopes(rows, numeric_axes)
    for axis, per in env.items():
        name = f"envelope-{_slug(axis)}.png"
        if _plot_envelope(out / name, axis, per, presets):
            plots.append(name)
        for kpi in per.values():
            for w in kpi["worst"]:
                w["reproduce"] = reproduce_command(campaign, w, out)
            kpi.pop("points")
    summary["envelopes"] = env
    from emulator import campaign_mu

    parsed = campaign_mu.presets_of(campaign)
    rows = _mu_from_kept_traces(campaign, rows, out, parsed)
    summary["mu"] = campaign_mu.mu_summary(rows, parsed)
    for e in summary["mu"].values():
        for g in e["groups"].values():
            for d in g.values():
                d["worst"]["reproduce"] = reproduce_command(campaign, d["worst"], out)
    if campaign_mu.plot(out / "mu.png", rows, summary["mu"]):
        plots.append("mu.png")
    errors = [{"key": r["key"], "preset": r["preset"], "error": r.get("error"),
               "reproduce": reproduce_command(campaign, r, out)}
              for r in rows if r.get("status") != "completed"]
    summary["failed_runs"] = errors[:50]
    summary["plots"] = plots
    (out / "campaign.json").write_text(json.dumps(_jsonable(summary), indent=2) + "\n")
    md = _markdown(campaign, summary, rows)
    (out / "campaign.md").write_text(md)
    return _short(summary)


def write_junit(campaign: Any, table: Any, path: Path) -> None:
    """JUnit XML: one test case per run, and one per run and requirement when there are any."""
    from emulator.campaign import reproduce_command

    rows = table.to_pylist() if table.num_rows else []
    suite = ET.Element("testsuite", name=f"campaign {campaign.name}")
    failures = errors = cases = 0
    for r in sorted(rows, key=lambda r: r.get("index", 0)):
        label = ", ".join(f"{k[5:]}={r[k]}" for k in r if k.startswith("axis."))
        cls = f"campaign.{campaign.name}.{r['preset']}"
        case = ET.SubElement(suite, "testcase", classname=cls, name=f"run {r['key']} ({label})",
                             time=f"{float(r.get('run_wall_s') or 0):.3f}")
        cases += 1
        if r.get("status") != "completed":
            el = ET.SubElement(case, "error" if r.get("status") == "error" else "failure",
                               message=str(r.get("error") or r.get("status")))
            el.text = reproduce_command(campaign, r)
            errors += r.get("status") == "error"
            failures += r.get("status") != "error"
        for k in sorted(x for x in r if x.startswith("verdict.") and r[x] is not None):
            req = k[len("verdict."):]
            c = ET.SubElement(suite, "testcase", classname=cls,
                              name=f"requirement {req} of run {r['key']}")
            cases += 1
            if not r[k]:
                failures += 1
                m = r.get(f"measured.{req}")
                el = ET.SubElement(c, "failure", message=f"{req} fails"
                                   + (f" (measured {m:g})" if isinstance(m, float) else ""))
                el.text = reproduce_command(campaign, r)
    suite.set("tests", str(cases))
    suite.set("failures", str(failures))
    suite.set("errors", str(errors))
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    ET.ElementTree(suite).write(path, encoding="utf-8", xml_declaration=True)


# ------------------------------------------------------------------ helpers


def _mu_from_kept_traces(campaign: Any, rows: list[dict], out: Path, presets: dict) -> list[dict]:
    """Rows without ``mu.*`` columns (from before they existed) filled from kept traces.

    A campaign run with ``--keep traces`` has each run's trace.parquet in
    ``runs/<key>/``; its μ columns are computed from it as the worker would.
    """
    from emulator.campaign_run import trace_mu_columns

    specs = {r.key: r for r in campaign.runs}
    filled = []
    for r in rows:
        trace = out / "runs" / str(r.get("key")) / "trace.parquet"
        spec = specs.get(r.get("key"))
        if r.get("mu.delta_k") is None and spec is not None and trace.exists() \
                and spec.preset in presets:
            r = {**r, **trace_mu_columns(trace, spec.scenario, presets[spec.preset])}
        filled.append(r)
    return filled


def _markdown(campaign: Any, s: dict, rows: list[dict]) -> str:
    lines = [f"# Campaign {campaign.name}", "", campaign.description, "",
             f"{s['rows']} of {s['runs']} runs on disk; base scenario "
             f"`{Path(campaign.scenario).name}`, presets {', '.join(campaign.presets)}.", "",
             "## Pass rates", "", "| preset | runs | passed | errors | incomplete |",
             "|---|---:|---:|---:|---:|"]
    for p, v in s["pass_rates"].items():
        lines.append(f"| {p} | {v['runs']} | {v['passed']} | {v['errors']} | {v['incomplete']} |")
    reqs = sorted({r for v in s["pass_rates"].values() for r in v["requirements"]})
    if reqs:
        lines += ["", "| requirement | " + " | ".join(s["pass_rates"]) + " |",
                  "|---|" + "---:|" * len(s["pass_rates"])]
        for q in reqs:
            lines.append(f"| `{q}` | " + " | ".join(
                _pct(v["requirements"].get(q)) for v in s["pass_rates"].values()) + " |")
    lines += ["", "## Smallest detectable fault (>= 95 % detection, no false alarm)", "",
              "`at threshold`: with the preset's threshold as the runs went; `at best`: with "
              "the lowest threshold that raises no false alarm in the preset's runs.", "",
              "| preset | threshold | kind | at threshold | at best (threshold) |",
              "|---|---:|---|---:|---:|"]
    for p, v in s["presets"].items():
        for kind, d in sorted(v["smallest_detectable"].items()):
            lines.append(f"| {p} | {_num(v['threshold'])} | {kind} | {_num(d['at_preset'])} | "
                         f"{_num(d['at_best'])} ({_num(d['best_threshold'])}) |")
    lines += ["", "## Detection per fault size at the preset's threshold", "",
              f"Detected runs of the size's runs, with the {100 * CONFIDENCE:.0f} % "
              "Clopper-Pearson interval of the detection probability: with few runs a "
              "size a few, the interval, not the fraction, says what the campaign shows.", "",
              "| preset | kind | size | detected | interval |", "|---|---|---:|---:|---|"]
    for p, v in s["presets"].items():
        for kind, d in sorted(v["smallest_detectable"].items()):
            for z in d["sizes"]:
                ci = z.get("detected_ci")
                lines.append(f"| {p} | {kind} | {_num(z['size'])} | {z.get('detected_n', '–')}"
                             f"/{z['runs']} | " + ("–" if ci is None else
                                                   f"{ci[0]:.2f} – {ci[1]:.2f}") + " |")
    lines += ["", "## Detection latency at the preset's threshold", "",
              "| preset | kind | runs | missed | median (s) | p95 (s) | max (s) |",
              "|---|---|---:|---:|---:|---:|---:|"]
    for p, v in s["presets"].items():
        for kind, d in sorted(v["latency"].items()):
            lines.append(f"| {p} | {kind} | {d['n']} | {d['missed']} | {_num(d['median'])} | "
                         f"{_num(d['p95'])} | {_num(d['max'])} |")
    if s["envelopes"]:
        lines += ["", "## KPI envelopes over the uncertainty axes", ""]
        for axis, per in s["envelopes"].items():
            lines += [f"### {axis}", "", "| KPI | min | max | worst run | reproduce |",
                      "|---|---:|---:|---|---|"]
            for label, k in per.items():
                w = k["worst"][0]
                lines.append(f"| {label} ({k['unit']}) | {_num(k['min'])} | {_num(k['max'])} | "
                             f"{w['preset']}, {axis} = {_num(w['axis_value'])} | "
                             f"`{w['reproduce']}` |")
            lines.append("")
    if s.get("mu"):
        from emulator.campaign_mu import markdown

        lines += markdown(s["mu"], lambda w: w.get("reproduce", w["key"]))
    if s["failed_runs"]:
        lines += ["## Runs that did not complete", ""]
        lines += [f"- {e['preset']} `{e['key']}`: {e['error']} — `{e['reproduce']}`"
                  for e in s["failed_runs"]]
        lines.append("")
    if s["plots"]:
        lines += ["## Plots", ""] + [f"![{p}]({p})" for p in s["plots"]]
    return "\n".join(lines) + "\n"


def _short(s: dict) -> str:
    lines = [f"campaign {s['campaign']}: {s['rows']}/{s['runs']} runs"]
    for p, v in s["pass_rates"].items():
        lines.append(f"  {p}: {v['passed']}/{v['runs']} passed, {v['errors']} errors")
    for p, v in s["presets"].items():
        for kind, d in sorted(v["smallest_detectable"].items()):
            lines.append(f"  {p}: smallest detectable {kind}: {_num(d['at_preset'])} "
                         f"(at the best threshold {_num(d['at_best'])})")
    return "\n".join(lines)


def _plot_roc(path: Path, curves: dict, threshold: float | None, preset: str) -> bool:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kinds = sorted({k for k, _ in curves})
    fig, axs = plt.subplots(1, len(kinds), figsize=(3.6 * len(kinds), 3.6), squeeze=False,
                            constrained_layout=True)
    for ax, kind in zip(axs[0], kinds):
        for (k, size), c in curves.items():
            if k != kind:
                continue
            line, = ax.step(c["p_false_alarm"], c["p_detect"], where="post",
                            label=f"{_num(size)} (n={c['n']})")
            if threshold is not None:
                i = int(np.searchsorted(c["thresholds"], threshold))
                i = min(i, len(c["thresholds"]) - 1)
                ax.plot(c["p_false_alarm"][i], c["p_detect"][i], "o", color=line.get_color())
        ax.set_title(f"{preset}: {kind}")
        ax.set_xlabel("false-alarm probability per run")
        ax.set_ylabel("detection probability")
        ax.set_xlim(-0.02, 1.02)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, title="size (o: preset threshold)", title_fontsize=7)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return True


def _plot_latency(path: Path, per_preset: dict[str, dict]) -> bool:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kinds = sorted({k for v in per_preset.values() for k in v})
    fig, ax = plt.subplots(figsize=(max(5.0, 1.2 * len(kinds) * len(per_preset)), 3.6),
                           constrained_layout=True)
    data, labels = [], []
    for kind in kinds:
        for p, v in per_preset.items():
            if kind in v and v[kind]["delays"]:
                data.append(np.array(v[kind]["delays"]) * 1e3)
                labels.append(f"{kind}\n{p}")
    if not data:
        plt.close(fig)
        return False
    ax.boxplot(data, whis=(5, 95))
    ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=7)
    ax.set_ylabel("detection delay (ms)")
    ax.set_title("detection latency at the preset's threshold (whiskers 5-95 %)")
    ax.grid(alpha=0.3)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return True


def _plot_envelope(path: Path, axis: str, per: dict, presets: Sequence[str]) -> bool:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, len(per), figsize=(3.4 * len(per), 3.2), squeeze=False,
                            constrained_layout=True)
    for ax, (label, k) in zip(axs[0], per.items()):
        for p in presets:
            pts = [(x, y) for x, y, q in k["points"] if q == p]
            if pts:
                ax.plot(*zip(*pts), ".", label=p, alpha=0.7)
        ax.set_xlabel(axis)
        ax.set_ylabel(f"{label} ({k['unit']})")
        ax.grid(alpha=0.3)
    axs[0][0].legend(fontsize=7)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return True


def _auc(c: dict) -> float:
    # thresholds ascend, so the false-alarm probability descends from about 1 to 0
    x = np.concatenate([[1.0], c["p_false_alarm"], [0.0]])
    y = np.concatenate([[1.0], c["p_detect"], [0.0]])
    return float(abs(np.trapezoid(y, x)))


def _max_abs(r: dict, prefix: str, suffix: str) -> float | None:
    vals = [abs(v) for k, v in r.items()
            if k.startswith(prefix) and k.endswith(suffix) and isinstance(v, (int, float))]
    return max(vals) if vals else None


def _abs(v: Any) -> float | None:
    return abs(v) if isinstance(v, (int, float)) else None


def _rate(vals: list) -> float | None:
    vals = [v for v in vals if v is not None]
    return sum(bool(v) for v in vals) / len(vals) if vals else None


def _pct(x: float | None) -> str:
    return "–" if x is None else f"{100 * x:.0f} %"


def _num(x: Any) -> str:
    if x is None:
        return "–"
    if isinstance(x, float):
        return f"{x:.4g}"
    return str(x)


def _slug(s: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in s).strip("-")


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return [_jsonable(v) for v in x.tolist()]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x

"""Figures 3–8 in the paper's layout and the self-contained HTML report of the study."""

from __future__ import annotations

import base64
import html
import math
from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr

from elsync._files import write_text
from elsync._version import __version__
from elsync.analysis.metrics import PER_DOF
from elsync.report import findings as findings_report
from elsync.report import robot
from elsync.report.figures import COLORS, LABELS, draw_chart, draw_forces, new_figure, run_colors, save_figure
from elsync.scenario import load_scenario
from elsync.sim.cf import per_dof
from elsync.study.findings import HEADLINE_RULE, SIMILAR, which_is_affected, with_late_region
from elsync.study.paper import (
    BASELINES,
    CASES,
    DIFFERENCE,
    FILTERED,
    HEADERS,
    SAMPLED,
    SCHEMES,
    WILD,
    baseline_comparison,
    cell,
    comparison,
    filter_comparison,
    headline,
    metric_unit,
)

# the rows the paper labels "Obs.-contr. error" and "Virt. vehicle error", by their scheme
ROW_TITLE = {"dynamic": "dynamic scheme", "kinematic": "kinematic scheme"}


def coordination_errors(ds: xr.Dataset) -> dict[str, xr.DataArray]:
    """The follower's position and velocity errors against its target, over ``dof``."""
    return {"position": per_dof(ds, "follower_position") - per_dof(ds, "coordination_target"),
            "velocity": per_dof(ds, "follower_velocity") - per_dof(ds, "coordination_target_velocity")}  # fmt: skip


def seed_bands(errors: list[dict[str, xr.DataArray]]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The 5 and 95 % points over seeds, at each instant and DOF, of runs' :func:`coordination_errors`."""
    return {k: tuple(np.percentile(np.stack([e[k].values for e in errors]), (5, 95), axis=0)) for k in errors[0]}


def paper_figure(runs: dict[str, xr.Dataset], path: Path, transient_end: float, title: str,
                 bands: dict | None = None, steady: tuple[float, float] | None = None) -> Path:  # fmt: skip
    """:func:`paper_panels` written to ``path``."""
    return save_figure(paper_panels(runs, transient_end, title, bands, steady), path)


def paper_panels(runs: dict[str, xr.Dataset], transient_end: float, title: str, bands: dict | None = None,
                 steady: tuple[float, float] | None = None):  # fmt: skip
    """The paper's Figures 3–8 layout. Rows: dynamic position, dynamic velocity, kinematic
    position, kinematic velocity errors; columns: the transient (0 to ``transient_end``) and the
    steady state; every panel on its own scale, with its unit. ``bands``: per scheme, the
    :func:`seed_bands` of its seeds, shaded behind seed 0's lines; ``steady``: the window the
    metrics are taken over, shaded in the right-hand panels and setting their scale (the paper's
    layout shows 20–100 s, the study measures over 60–100 s: scaled to the whole of it, a slow
    follower's tail squeezed the window its metrics judge to a flat line)."""
    fig = new_figure(figsize=(11, 11))
    axes = fig.subplots(4, 2, gridspec_kw={"width_ratios": [1, 1.6]})  # fmt: skip
    units = {"position": "[m], [rad]", "velocity": "[m/s], [rad/s]"}
    for r, (scheme, kind) in enumerate((s, k) for s in SCHEMES for k in ("position", "velocity")):
        ds = runs[scheme]
        err, unit = coordination_errors(ds)[kind], units[kind]
        band = (bands or {}).get(scheme, {}).get(kind)
        for c, window in enumerate(((0.0, transient_end), (transient_end, float(ds.time[-1])))):
            ax = axes[r, c]
            part = err.sel(time=slice(*window))
            step = max(1, part.sizes["time"] // 2000)  # ≥ 2000 points a line
            shown = part.isel(time=slice(None, None, step))
            inside = (ds.time.values >= window[0] - 1e-9) & (ds.time.values <= window[1] + 1e-9)
            for i, dof in enumerate(ds.dof.values):
                # (the heading's rate, the noisiest trace of the velocity rows, below the lengths')
                z = 1.9 if dof == "psi" else 2.0
                if band is not None:
                    lo, hi = (b[inside][::step, i] for b in band)
                    ax.fill_between(shown.time, lo, hi, color=COLORS[dof], alpha=0.2, lw=0, zorder=z - 0.5)
                ax.plot(shown.time, shown.sel(dof=dof), color=COLORS[dof], lw=0.9, label=LABELS[dof], zorder=z)
            ax.set_xlim(*window)
            ax.grid(alpha=0.3)
            scaled = c == 1 and steady is not None and err.sel(time=slice(*steady)).sizes["time"] > 0
            if c == 1 and steady is not None:
                ax.axvspan(*steady, color="0.94", lw=0, zorder=0)
            if scaled:
                inside &= (ds.time.values >= steady[0] - 1e-9) & (ds.time.values <= steady[1] + 1e-9)
                part = err.sel(time=slice(*steady))
            # each panel on its own scale: the paper's ±2 flattens the velocity rows
            widest = [np.abs(part).max()] + ([np.abs(b[inside]).max() for b in band] if band is not None else [])
            lim = float(max(widest)) * 1.15 or 1.0
            ax.set_ylim(-lim, lim)
            ax.set_ylabel(f"{ROW_TITLE[scheme]}\n{kind} {unit}" if c == 0 else f"{kind} {unit}", fontsize=8)
            ax.set_title(f"{scheme} scheme · {kind} error · {window[0]:g}–{window[1]:g} s"
                         + (" · scaled to the grey window" if scaled else ""), fontsize=9)  # fmt: skip
            if r == 3:
                ax.set_xlabel("time [s]")
    # the DOFs' legend the figure's, below the panels (on a panel it covered the errors)
    fig.legend(*axes[0, 1].get_legend_handles_labels(), ncol=3, loc="outside lower center", fontsize=9)
    seeds = f"; shaded: 5–95 % of {bands['seeds']} seeds" if bands else ""
    grey = ("" if steady is None else f"\ngrey: the window the metrics are taken over, {steady[0]:g}–{steady[1]:g} s; "
            "the right-hand panels are scaled to it")  # fmt: skip
    fig.suptitle(f"{title}: the errors, follower minus its target (the leader), x, y [m] and ψ [rad]{seeds}{grey}")
    return fig


OVERVIEW_END = 40.0  # the paths and forces of the report's overviews: the transient and the start of the steady state


def overview_figure(runs: dict[str, xr.Dataset], path: Path, limits, title: str, t_end: float = OVERVIEW_END) -> Path:
    """One case's paths (hulls at scale every 5 s) above its forces per DOF against Section
    4.5's actuator limits, both schemes, over 0–``t_end`` s."""
    fig = new_figure(figsize=(11, 8.5))
    grid = fig.add_gridspec(4, 1, height_ratios=[1.6, 1, 1, 1])
    draw_chart(fig.add_subplot(grid[0]), runs, 5.0, t_end)
    first = fig.add_subplot(grid[1])
    axes = [first] + [fig.add_subplot(grid[i], sharex=first) for i in (2, 3)]
    draw_forces(axes, runs, limits, t_end)
    fig.suptitle(f"{title}: paths (hulls every 5 s at scale) and forces (thick: what the actuators gave; thin: "
                 "the command)", fontsize=10)  # fmt: skip
    return save_figure(fig, path, dpi=90)


def write_figures(first: dict, folder: Path, pool, spread: dict | None = None) -> dict:
    """Figures 3–8 and each case's paths and forces (``paths_figN``), each rendered by ``pool``
    (a ``concurrent.futures`` executor): futures of their paths by figure name. ``spread``: the
    :func:`coordination_errors` of every seed by (scenario, scheme), for the 5–95 % bands of
    the random cases."""
    out = {}
    limits = load_scenario("paper/saturation").saturation_limits
    for case in CASES:
        if not all((case.scenario, s) in first for s in SCHEMES):
            continue  # a run of the figure failed (the report lists it)
        runs = {s: first[(case.scenario, s)] for s in SCHEMES}
        title = f"{case.figure.replace('fig', 'Figure ')}: {case.scenario} (seed 0)"
        seeds = {s: (spread or {}).get((case.scenario, s), []) for s in SCHEMES}
        bands = None
        if all(len(v) > 1 for v in seeds.values()):
            bands = {s: seed_bands(v) for s, v in seeds.items()} | {"seeds": min(len(v) for v in seeds.values())}
        out[case.figure] = pool.submit(paper_figure, runs, folder / f"{case.figure}.png", case.transient_end, title,
                                       bands, load_scenario(case.scenario).window)  # fmt: skip
        out[f"paths_{case.figure}"] = pool.submit(overview_figure, runs, folder / f"paths_{case.figure}.png", limits,
                                                  f"{case.scenario} (seed 0)")  # fmt: skip
    return out


def _img(path: Path) -> str:
    data = base64.b64encode(path.read_bytes()).decode()
    return f'<img alt="{path.stem}" src="data:image/png;base64,{data}" style="max-width:100%">'


def _gains_table(overrides: dict | None = None) -> str:
    sc = load_scenario("paper/nominal", overrides)
    rows = []
    for scheme in (*SCHEMES, *BASELINES):
        g = sc.gains(scheme)
        # (4 significant figures: rounded to 4 decimals, a Kp of 0.001286 read 0.0013)
        cells = "; ".join(f"{k} = " + (f"[{', '.join(f'{x:.4g}' for x in np.diag(v))}]" if v.ndim == 2
                                       else f"{float(v):.4g}") for k, v in g.items())  # fmt: skip
        rows.append(f"<tr><th>{scheme}</th><td>{html.escape(cells)}</td></tr>")
    return f"<table><tr><th>scheme</th><th>gains (diagonals of the matrix gains)</th></tr>{''.join(rows)}</table>"


def _nominal_region(summary: pd.DataFrame, scheme: str) -> float:
    row = summary[(summary.scenario == "paper/nominal") & (summary.scheme == scheme)
                  & (summary.metric == "coordination_error_region")]  # fmt: skip
    return float(row["median"].iloc[0]) if len(row) else math.nan


def _baselines_intro(summary: pd.DataFrame, overrides: dict | None) -> str:
    """The baselines' set-up, read from the scenarios, and how they do without noise, from the numbers."""
    nominal = load_scenario("paper/nominal", overrides)
    hg, dv = nominal.gains("highgain"), nominal.gains("derivative")
    wild, sampled = load_scenario(WILD).noise, load_scenario(SAMPLED)
    limits = load_scenario("paper/saturation").saturation_limits
    schemes = min(_nominal_region(summary, s) for s in SCHEMES)
    better = [b for b in BASELINES if _nominal_region(summary, b) < schemes]
    verdict = ("both baselines do better than the paper's schemes" if len(better) == len(BASELINES)
               else "neither baseline does better than the paper's schemes" if not better
               else f"{better[0]} does better than the paper's schemes")  # fmt: skip
    return (f"The paper's motivation, measured: the same coordination law (32) with the dynamic scheme's Λ, Kp, Kd, "
            f"fed by a high-gain observer (ε = {float(hg['eps']):g}) or a filtered derivative (ω = "
            f"{float(dv['omega']):g} rad/s, ζ = {float(dv['zeta']):g}) of the measured leader position, on paper/noise "
            f"and on {WILD} (the same with wild points: {100 * wild.wild_probability:g} % of the samples off by "
            f"{wild.wild_magnitude:g} m, or rad in heading), and by the raw backward differences of the samples on "
            f"{SAMPLED} (the controller sampled at {1 / sampled.dt:g} Hz, for every scheme of that row) (medians over "
            f"seeds, worst of x and y). Without noise (paper/nominal rows of the table: error regions "
            + ", ".join(f"{b} {_nominal_region(summary, b):.4g}" for b in (*BASELINES, *SCHEMES))
            + f" m) {verdict} in the region, with force peaks of "
            + ", ".join(f"{b} {headline(summary, 'paper/nominal', b, 'tau_peak')[0]:.3g} N"
                        for b in (*BASELINES, *SCHEMES))
            + f" (worst of surge and sway; Cybership II's actuators give {limits[0]:g} and {limits[1]:g} N); with it, "
            "see the figure \"baselines\".")


def _baselines_html(summary: pd.DataFrame) -> str:
    items = []
    rows = (baseline_comparison(summary) + baseline_comparison(summary, WILD)
            + baseline_comparison(summary, SAMPLED, DIFFERENCE))  # fmt: skip
    for b in rows:
        metric = b["metric"].replace("_", " ")
        items.append(f"<li>{b['scenario']}, <b>{b['baseline']}</b>: {metric} {_valued(b['value'], b['metric'])} = "
                     f"× {_times(b['x_kinematic'])} the kinematic scheme's, "
                     f"× {_times(b['x_dynamic'])} the dynamic scheme's</li>")  # fmt: skip
    return "<ul>" + "".join(items) + "</ul>"


def _scenario_block(name: str) -> str:
    sc = load_scenario(name)
    d, n, s = sc.disturbances, sc.noise, sc.saturation
    parts = []
    if sc.control != sc.follower.plant:
        parts.append(f"control model: inertia × {sc.control.inertia_scale}, damping {sc.control.damping}")
    if d.current.enabled:
        c = d.current
        parts.append(f"current V_c = {c.bias} + {c.amplitude} sin({c.frequency} t) (m/s, m/s, rad/s; earth frame)")
    if d.force.enabled:
        f = d.force
        parts.append(f"force w = {f.bias} + {f.amplitude} sin({f.frequency} t) + N(0, {f.std}²) "
                     "(N, N, N m; earth frame)")
    if n.enabled:
        parts.append(f"measurement y = x + {n.amplitude} sin({n.frequency} t) + N(0, {n.std}²) (m, m, rad) on "
                     + " and ".join(w for w, on in (("leader", n.leader), ("follower", n.follower)) if on))
    if s.enabled:
        parts.append(f"actuator limits ±{list(sc.saturation_limits)} (N, N, N m)")
    return html.escape("; ".join(parts) or "no disturbance, exact control model")


_VERDICT = {True: "<span class=ok>agrees with the paper</span>", None: "<span>the rule does not apply</span>",
            False: "<span class=bad>disagrees with the paper</span>"}  # fmt: skip


def _comparison_html(summary: pd.DataFrame, gain_space: dict | None = None, beside: pd.DataFrame | None = None) -> str:
    items = []
    space = (gain_space or {}).get("findings", {})
    theorem4 = {c["case"].scenario: c for c in comparison(beside)} if beside is not None else {}
    for c in comparison(summary):
        case, vals = c["case"], c["values"]
        metric = case.metric.replace("_", " ")
        k, d = (_valued(vals[s][0], case.metric) for s in ("kinematic", "dynamic"))
        measured = (f"{metric}: kinematic {k} (× {vals['kinematic'][1]:.2f} of nominal), "
                    f"dynamic {d} (× {vals['dynamic'][1]:.2f} of nominal); "
                    + which_is_affected(vals["kinematic"][1], vals["dynamic"][1]).replace(
                        f"the {c['more']} scheme", f"the <b>{c['more']}</b> scheme") + ".")  # fmt: skip
        verdict = _VERDICT[c["agrees"]]
        quote = html.escape(case.statement) + (" [reconstructed: the paper's text is cut off here]"
                                               if c["reconstructed"] else "")  # fmt: skip
        share = ""
        if (f := space.get(case.scenario)) and f["pairs"]:
            lo, hi = f["interval95"]
            share = (f" Across the gain space: the rule holds on <b>{100 * f['fraction']:.0f} %</b> of {f['pairs']} "
                     f"pairs (95 %: {100 * lo:.0f}–{100 * hi:.0f} %; matched pairs of {gain_space['samples']} drawn, "
                     "where the rule applies).")  # fmt: skip
        elif f:
            share = " Across the gain space: no pair it applies to."
        if (t := theorem4.get(case.scenario)) is not None:
            share += f" With the Theorem-4 gains (paper/theorem4): {html.escape(t['note'])} → {_VERDICT[t['agrees']]}."
        items.append(f"<li><b>{case.scenario}</b> — measured: {measured} The paper: “{quote}” Rule: "
                     f"{html.escape(c['rule'])} ({html.escape(c['note'])}) → {verdict}.{share}</li>")  # fmt: skip
    return "<ul>" + "".join(items) + "</ul>"


def _in_short(summary: pd.DataFrame, gain_space: dict | None, overrides: dict | None = None) -> str:
    """The verdicts in one paragraph: which of the paper's statements the study reproduces."""
    groups: dict = {True: [], False: [], None: []}
    notes = {}
    for c in comparison(summary):
        groups[c["agrees"]].append(c["case"].scenario)
        notes[c["case"].scenario] = c["note"]
    space = (gain_space or {}).get("findings", {})

    def named(names: list[str]) -> str:
        return ", ".join(f"<b>{n}</b>" + (f" ({100 * space[n]['fraction']:.0f} % of {space[n]['pairs']} gain pairs)"
                                          if space.get(n, {}).get("pairs") else "") for n in names)  # fmt: skip

    n = len(groups[True])
    parts = [f"{n} of the paper's {sum(map(len, groups.values()))} statements on the disturbed cases "
             f"{'agrees' if n == 1 else 'agree'} with what was measured" + (f": {named(groups[True])}" if n else "")]
    if groups[False]:
        parts.append(f"{len(groups[False])} {'disagrees' if len(groups[False]) == 1 else 'disagree'}: "
                     f"{named(groups[False])}")  # fmt: skip
    if groups[None]:
        parts.append("the rule does not apply to " + ", ".join(f"<b>{n}</b> ({html.escape(notes[n])})"
                                                              for n in groups[None]))  # fmt: skip
    across = (" The shares in parentheses: of the matched gain pairs across the gain space where the same rule holds "
              "(see “The findings across the gain space”)." if space else "")
    gains = "the gains file's gains" if overrides else "the shipped gains"
    return (f"<p><b>In short</b>, with {gains}: {'; '.join(parts)}. Each verdict is a written rule on the "
            f"measured ratios (see “Comparison”).{across}</p>")


def _captions(summary: pd.DataFrame) -> dict[str, str]:
    """A line under each of Figures 3–8 and each case's paths figure: what it shows, measured."""
    try:
        verdicts = {c["case"].scenario: c for c in comparison(summary)}
    except (KeyError, ValueError, IndexError):
        verdicts = {}  # (a case's runs failed: the figures that were drawn go without the verdicts)
    out = {}
    for case in CASES:
        region = {s: headline(summary, case.scenario, s, "coordination_error_region") for s in SCHEMES}
        said = "; ".join(f"{s} {_number(v, '.3g')} m" + (f" (× {_number(r, '.2f')} of nominal)"
                                                          if case.scenario != "paper/nominal" else "")
                         for s, (v, r) in region.items())  # fmt: skip
        line = f"The x–y error region over the grey window (medians over seeds): {said}."
        if (c := verdicts.get(case.scenario)) is not None:
            metric = case.metric.replace("_", " ")
            if case.metric != "coordination_error_region" and all(math.isfinite(c["values"][s][0]) for s in SCHEMES):
                line += " The rule reads the " + metric + ": " + "; ".join(
                    f"{s} {_valued(c['values'][s][0], case.metric)} (× {_number(c['values'][s][1], '.2f')})"
                    for s in SCHEMES) + "."  # fmt: skip
            line += f" → {_VERDICT[c['agrees']]} (see “Comparison”)."
        out[case.figure] = f"<p>{line}</p>"
        peaks = "; ".join(f"{s} {_number(headline(summary, case.scenario, s, 'tau_peak')[0], '.3g')} N"
                          for s in SCHEMES)  # fmt: skip
        out[f"paths_{case.figure}"] = (f"<p>The legends' peaks are over the {OVERVIEW_END:g} s drawn; over the whole "
                                       f"run (worst of surge and sway, medians over seeds): {peaks}.</p>")  # fmt: skip
    return out


def _window_html(summary: pd.DataFrame, overrides: dict | None = None) -> str:
    """Each case's error region over the steady window beside the same over the window's second
    half, when the region is reached, and the verdicts of the region's rules with the second
    half's: where an error still converges as the window opens, its region is the tail of the
    transient (its first instant), not what it converges to."""
    region, late = "coordination_error_region", "coordination_error_region_late"
    swapped = with_late_region(summary)
    verdicts = {c["case"].scenario: c["agrees"] for c in comparison(summary)}
    verdicts_late = {c["case"].scenario: c["agrees"] for c in comparison(swapped)}
    rows, windows = [], set()
    for case in CASES:
        if case.metric != region:
            continue
        sc = load_scenario(case.scenario, overrides)
        lo, hi = sc.window
        windows.add((lo, lo + (hi - lo) / 2, hi))
        cells = ""
        for s in SCHEMES:
            whole, ratio = headline(summary, case.scenario, s, region)
            second, ratio2 = headline(summary, case.scenario, s, late)
            at = headline(summary, case.scenario, s, "coordination_error_region_time")[0]
            start = " <b>at the window's start</b>" if at <= lo + sc.dt / 2 else ""
            cells += (f"<td>{whole:.4g} m (× {ratio:.2f}), reached at t = {at:.3g} s{start}</td>"
                      f"<td>{second:.4g} m (× {ratio2:.2f})</td>")  # fmt: skip
        verdict = ("" if case.scenario == CASES[0].scenario else
                   f"<td>{_VERDICT[verdicts.get(case.scenario)]} → {_VERDICT[verdicts_late.get(case.scenario)]}</td>")
        rows.append(f"<tr><th>{case.scenario}</th>{cells}{verdict or '<td>—</td>'}</tr>")
    spans = "; ".join(f"{lo:g}–{hi:g} s and {mid:g}–{hi:g} s" for lo, mid, hi in sorted(windows))
    head = "".join(f"<th>{s}: the window</th><th>{s}: its second half</th>" for s in SCHEMES)
    return (f"<p>The error region (× its nominal value) over the steady window and over its second half ({spans}), "
            "medians over seeds, with the instant the window's region is reached. A region reached at the window's "
            "first instant is the error still converging: the tail of the transient, not the region it converges "
            "to, which the second half measures. The last column: each region rule's verdict with the window's "
            "regions → with its second half's.</p>"
            f"<table><tr><th>case</th>{head}<th>verdict</th></tr>{''.join(rows)}</table>")


def _filter_html(summary: pd.DataFrame) -> str:
    items = [f"<li><b>{r['scheme']}</b>, {r['metric'].replace('_', ' ')}: {_valued(r['noise'], r['metric'])} → "
             f"{_valued(r['filtered'], r['metric'])} (× {r['ratio']:.2f})</li>" for r in filter_comparison(summary)]
    return "<ul>" + "".join(items) + "</ul>"


def _others_html(summary: pd.DataFrame, others: tuple[str, ...]) -> str:
    """Other registered schemes beside the paper's two: the headline of every case."""
    if not others:
        return ""
    rows = []
    for case in CASES:
        vals = {s: headline(summary, case.scenario, s, case.metric) for s in (*SCHEMES, *others)}
        cells = "".join(f"<td>{_valued(vals[s][0], case.metric)} (× {vals[s][1]:.2f})</td>"
                        for s in (*SCHEMES, *others))  # fmt: skip
        rows.append(f"<tr><th>{case.scenario}</th><td>{case.metric.replace('_', ' ')}</td>{cells}</tr>")
    head = "".join(f"<th>{s}</th>" for s in (*SCHEMES, *others))
    names = ", ".join(others)
    return (f"<h2>Other schemes</h2><p>Registered schemes run on every case with the same protocol ({names};"
            " elsync.schemes): each case's headline metric, its median over seeds and, in brackets, its ratio to the"
            f" same scheme's nominal value.</p><table><tr><th>case</th><th>metric</th>{head}</tr>{''.join(rows)}"
            "</table>")  # fmt: skip


def _settling(m: dict) -> str:
    """A run's settling time, or that it does not settle and why."""
    t = m["settling_time"]
    return f"{t:.3g}" if t == t else f"not settled ({m.get('settling_status', 'NaN')})"


def _two_sided_html(per: dict | None) -> str:
    if not per:
        return ""
    rows = "".join(f"<tr><th>{name}</th><td>{m['scheme']}</td><td>{m['coordination_error_region']:.4g}</td>"
                   f"<td>{max(m['estimation_velocity_bound'][:2]):.4g}</td><td>{max(m['tau_peak']):.4g}</td>"
                   f"<td>{_settling(m)}</td></tr>" for name, m in per.items())  # fmt: skip
    return ("<h2>Two-sided replenishment</h2><p>paper/unrep-two-sided: the supply ship of paper/nominal and two "
            "receiving ships 0.6 m abeam (40 m at full scale), to port with the kinematic scheme and to starboard "
            "with the dynamic one, each seeing only its own measurement of the supply ship (figure \"two_sided\"). "
            "</p><table><tr><th>follower</th><th>scheme</th><th>error region [m]</th><th>leader-velocity estimate "
            f"bound, x–y [m/s]</th><th>peak force [N]</th><th>settling [s]</th></tr>{rows}</table>")  # fmt: skip


def _safe(section, *args) -> str:
    """A section of the report, or a line saying it is missing where its runs failed."""
    try:
        return section(*args)
    except (KeyError, ValueError, IndexError) as exc:
        return f"<p><i>(this section needs runs that failed: {html.escape(str(exc))})</i></p>"


def _failed_html(failed: list[tuple[str, str]]) -> str:
    if not failed:
        return ""
    items = "".join(f"<li><code>{html.escape(d)}</code>: {html.escape(reason)}</li>" for d, reason in failed)
    return (f"<h2>Failed runs</h2><p>{len(failed)} runs failed and are left out of the table and the figures "
            f"(each recorded as failed.json in its folder; <code>elsync paper --retry-failed</code> runs them "
            f"again):</p><ul>{items}</ul>")


def write_report(path: Path, summary: pd.DataFrame, figures: dict[str, Path], seeds: int,
                 overrides: dict | None = None, robots: tuple[list, dict] | None = None,
                 others: tuple[str, ...] = (), two_sided: dict | None = None,
                 failed: list[tuple[str, str]] | None = None, gain_space: dict | None = None,
                 beside: pd.DataFrame | None = None, command: str | None = None, made: str | None = None,
                 ) -> Path:  # fmt: skip
    """The self-contained HTML report; ``robots``: the robot section's records and figures;
    ``others``: other schemes run on every case; ``two_sided``: the two-sided run's metrics;
    ``failed``: the runs that failed (folder, reason); ``gain_space``: what ``elsync findings``
    found (findings.json's content), set beside each verdict and in a section of its own;
    ``beside``: the summary of the cases run with the Theorem-4 gains, their verdicts beside;
    ``command``: the command line that made it; ``made``: when (default: now)."""
    robot_html = _safe(robot.section_html, *robots, _img) if robots else ""
    figure = gain_space.get("figure") if gain_space else None
    space_html = (_safe(findings_report.section_html, gain_space, Path(figure) if figure and Path(figure).exists()
                        else None, _img) if gain_space else "")  # fmt: skip
    figures = {k: p for k, p in figures.items() if p is not None}
    summary = summary[summary.scenario.str.startswith("paper/")]
    table = _table_html(summary[summary.metric.isin(COMPARED)])
    full = _table_html(summary)
    scen = "".join(f"<tr><th>{c.scenario}</th><td>{c.figure}</td><td>{_scenario_block(c.scenario)}</td></tr>"
                   for c in CASES)  # fmt: skip
    headings = {c.figure: f"{c.figure.replace('fig', 'Figure ')}, {c.scenario}: the errors over time" for c in CASES}
    headings |= {f"paths_{c.figure}": f"{c.scenario}: paths and forces" for c in CASES}
    headings |= {"baselines": "Baselines: the same law fed by generic estimators",
                 "two_sided": "Two-sided replenishment: paths and errors"}  # fmt: skip
    order = [k for c in CASES for k in (c.figure, f"paths_{c.figure}")]
    captions = _captions(summary)
    figs = "".join(f"<h3>{html.escape(headings.get(k, k))}</h3>{_img(figures[k])}{captions.get(k, '')}"
                   for k in [*(k for k in order if k in figures), *(k for k in figures if k not in order)])  # fmt: skip
    nominal, wave = load_scenario("paper/nominal", overrides), load_scenario(FILTERED).wave_filter
    doc = f"""<!doctype html><html><head><meta charset="utf-8"><title>elsync: the paper's comparison</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:auto;padding:1em}}
table{{border-collapse:collapse;font-size:13px;display:block;max-width:100%;overflow-x:auto}}
td,th{{border:1px solid #ccc;padding:3px 6px}} img{{max-width:100%}}
.ok{{color:#070}} .bad{{color:#b00;font-weight:bold}}</style></head><body>
<h1>Kinematic vs dynamic observers for output coordination control: Section 4 reproduced</h1>
<p>Reproducing and testing E. Kyrkjebø, “Dynamic and kinematic observers for output coordination control of
Euler–Lagrange systems: a comparison and applications”, <i>Modeling, Identification and Control</i> (MIC), 2015.
Made by elsync {__version__} on {html.escape(made or _now())}{_command_html(command)}.
Cybership II leader and follower, RK4 at dt = {nominal.dt:g} s over {nominal.t_end:g} s. Random scenarios (force,
noise) over {seeds} seeds; medians and 5–95 % ranges below. Errors are follower minus leader (or its station).</p>
{_safe(_in_short, summary, gain_space, overrides)}
{TOC}
<h2>Scenarios</h2><table><tr><th>scenario</th><th>figure</th><th>definition</th></tr>{scen}</table>
<h2>Gains</h2><p>One set per scheme for every scenario (paper's protocol: equal initial values, both converging
to a region of about the same size in the nominal case){" — here overridden by a gains file" if overrides else ""}.
{"" if overrides else "The shipped set is not tuned by hand: it is one pair of <code>elsync findings --samples 200 "
 "--seeds 5</code>, chosen by a written rule, " + html.escape(HEADLINE_RULE) + " (the scenario file "
 "paper/nominal.toml names the pair). "}The gains that pass Theorem 4's sufficient conditions are kept as
paper/theorem4; every verdict below is followed by the same rule's verdict with them.</p>
{_gains_table(overrides)}
<h2>Comparison</h2><p>Generated from the measured numbers: the headline is the named metric — the x–y error region,
or for per-DOF metrics its worst position DOF (x or y) — as a median over seeds, and its ratio to the same scheme's
nominal value of that DOF (so a ratio can be that of a DOF whose nominal value is small). Each verdict comes from
the written rule beside it; where <code>elsync findings</code> ran, the share of the gain space (pairs drawn by
the same protocol) on which the rule holds follows it.</p>
{_safe(_comparison_html, summary, gain_space, beside)}
<h2>The steady window</h2>{_safe(_window_html, summary, overrides)}
<h2>Baselines</h2><p>{_safe(_baselines_intro, summary, overrides)}</p>
{_safe(_baselines_html, summary)}
<h2>Wave filter</h2><p>Section 4.4 suggests a band-limited filter on the measurements: {FILTERED} is
paper/noise with a second-order low-pass (ω = {wave.omega:g} rad/s, ζ = {wave.zeta:g}) on both measured
positions, inside the follower's controller. Medians over seeds, worst of x and y, paper/noise → filtered:</p>
{_safe(_filter_html, summary)}
<p>Its lag limits the cut-off: lower ones destabilize the loops with these gains, the dynamic one first (see the
scenario file).</p>
<h2>Table</h2><p>The metrics the comparison reads, per case, scheme and DOF (units per row; the region is the
x–y one, in metres, the settling time in seconds). The region: the largest x–y error norm over the steady window.
The settling time: the first instant after which that norm stays within twice the run's own region (its band);
the settling time in the common band: the same within the band of the scheme's nominal run (twice its nominal
region, seed 0), so that a disturbed run is timed against the band its nominal one settled into. —: no number (a
settling time where the error does not settle, with its reason in the run's metrics.json, or a ratio without a
nominal value or of an instant); seeds: how many of the case's runs gave a number.</p>
<details><summary>The comparison's metrics, per case, scheme and DOF</summary>{table}</details>
<details><summary>Every metric of the ship cases (as <code>summary.csv</code> and <code>summary.md</code> have
them; the arms' are there too, and in their section's table)</summary>{full}
</details>
<h2>The kinematic scheme's steady error</h2><p>{_safe(_offset_html, summary, overrides)}</p>
<h2>Figures</h2><p>Layout of the paper's Figures 3–8: dynamic scheme in the top two rows, kinematic in the bottom
two; left the transient, right what follows, scaled to the metrics' steady window (grey; Figure 8's transient runs
to 60 s, as the paper's does; each case's window is its own, see "The steady window"). All four rows show the
follower minus its
target, where the paper's labels are the dynamic scheme's "Obs.-contr. error" and the kinematic one's "Virt. vehicle
error". After each, the same case's paths (the leader and
both followers, the hulls at scale) and the followers' forces against Cybership II's actuator limits (Section 4.5's,
shaded; the scale logarithmic beyond them), over the first {OVERVIEW_END:g} s.</p>{figs}
{_safe(_others_html, summary, others)}
{_failed_html(failed or [])}
{space_html}
{_two_sided_html(two_sided)}
{robot_html}
</body></html>"""
    write_text(path, _with_contents(doc))
    return path


COMPARED = ("coordination_error_region", "coordination_error_bound", "coordination_velocity_error_bound",
            "estimation_velocity_bound", "tau_peak", "tau_rms", "settling_time", "settling_time_common_band")
TOC = "<!--contents-->"
# a ship's units, as its runs record them: the headline values' (of x or y) from study.paper.metric_unit
_SHIP_UNITS = {"dof": ["x", "y", "psi"], "dof_units": ["m", "m", "rad"], "force_units": ["N", "N", "N m"]}


def _number(value: float, spec: str) -> str:
    """A number as ``spec`` has it, or the report's dash where there is none (a run failed)."""
    return format(value, spec) if math.isfinite(value) else "—"


def _times(ratio: float) -> str:
    """A ratio to three significant figures, without an exponent (5581, not 5.58e+03)."""
    return f"{ratio:.3g}" if not abs(ratio) >= 1000 else f"{ratio:.0f}"


def _valued(value: float, metric: str) -> str:
    """A headline value (of x or y, for a per-DOF metric) with its unit: ``0.1029 m``."""
    unit = metric_unit(metric, _SHIP_UNITS, 0 if metric in PER_DOF else None)
    return f"{value:.4g} {unit}" if unit not in ("", "1") else f"{value:.4g}"


def _table_html(rows: pd.DataFrame) -> str:
    """A summary's rows as summary.md has them: its headers, a ratio to 3 figures, a value to 4."""
    shown = rows.rename(columns=HEADERS)
    return shown.to_html(index=False, float_format=lambda v: f"{v:.4g}", border=0, na_rep="—",
                         formatters={"× nominal": lambda v: cell(v, ".3g")})  # fmt: skip


def _command_html(command: str | None) -> str:
    return f" with <code>{html.escape(command)}</code>" if command else ""


def _now() -> str:
    import datetime

    return datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")


def _with_contents(doc: str) -> str:
    """The report with an id on each section heading and their list where :data:`TOC` stands."""
    import re

    entries = []

    def anchor(m: re.Match) -> str:
        title = m.group(1)
        slug = re.sub(r"[^a-z0-9]+", "-", re.sub(r"<[^>]+>", "", title).lower()).strip("-")
        entries.append(f'<li><a href="#{slug}">{title}</a></li>')
        return f'<h2 id="{slug}">{title}</h2>'

    doc = re.sub(r"<h2>(.*?)</h2>", anchor, doc)
    return doc.replace(TOC, f"<nav><b>Contents</b><ol>{''.join(entries)}</ol></nav>", 1)


def _offset_html(summary: pd.DataFrame, overrides: dict | None) -> str:
    """Why the kinematic follower keeps a steady error (the constant x offset of its figures):
    eq. (21) is driven by −M L1 J(xm) νm, so with the leader at a steady speed the error settles
    where Kp e + Kd Λ e balances it, e ≈ −M L1 ẋm / (Kp + Kd Λ); predicted against measured."""
    from elsync.plants import make_plant

    sc = load_scenario("paper/nominal", overrides)
    g = sc.gains("kinematic")
    mass = float(make_plant(sc.control).M(np.zeros(3))[0, 0])  # surge, heading 0
    speed = float(sc.leader.reference.U)
    stiffness = float(g["Kp"][0, 0] + g["Kd"][0, 0] * g["lam"][0, 0])
    predicted = mass * float(g["L1"][0, 0]) * speed / stiffness

    def x_bound(scenario: str) -> float:
        x = summary[(summary.scenario == scenario) & (summary.scheme == "kinematic")
                    & (summary.metric == "coordination_error_bound") & (summary.dof == "x")]["median"]  # fmt: skip
        return float(x.iloc[0]) if len(x) else math.nan

    measured = headline(summary, "paper/nominal", "kinematic", "coordination_error_bound")
    nominal_x = x_bound("paper/nominal")
    shown = f"{nominal_x:.3g} m" if nominal_x == nominal_x else f"{measured[0]:.3g} m (worst of x, y)"
    # the model error scales M in the controller (its model): the offset by the same factor
    erred = load_scenario("paper/model-error", overrides)
    scaled = float(make_plant(erred.control).M(np.zeros(3))[0, 0]) / mass
    erred_x = x_bound("paper/model-error")
    region = headline(summary, "paper/model-error", "kinematic", "coordination_error_region")[1]
    # (said only where the measured growth is the predicted one: with other gains it need not be)
    agrees = nominal_x > 0 and math.isfinite(erred_x) and abs(erred_x / nominal_x / scaled - 1) < 0.1
    model_error = ("" if not (agrees and math.isfinite(region)) else
                   f" With the model error (paper/model-error: the control model's surge mass × {scaled:.3g}) the same "
                   f"balance predicts × {scaled:.3g}, {scaled * predicted:.3g} m; measured {erred_x:.3g} m, "
                   f"× {erred_x / nominal_x:.3g} of nominal. The kinematic region's growth in that case, "
                   f"× {region:.3g} against the rule's × {SIMILAR:g} for “similar to nominal”, is this offset's: the "
                   "push −M L1 J(xm) νm grows with the model's mass.")  # fmt: skip
    return (f"Its closed loop (21) is driven by −M L1 J(xm) νm: while the leader moves at its steady speed, the error "
            f"settles where the controller's stiffness Kp + Kd Λ balances that push, e ≈ −M L1 ẋm / (Kp + Kd Λ). In "
            f"x (surge: M = {mass:.3g} kg, L1 = {float(g['L1'][0, 0]):.3g}, ẋm ≈ U = {speed:g} m/s, Kp + Kd Λ = "
            f"{stiffness:.3g} N/m) that is {predicted:.3g} m, against the steady x error bound measured, {shown}: "
            "the constant x offset of the kinematic rows of the figures is this, not a bias of the observer. The "
            "dynamic scheme's closed loop has no such term: Theorem 4 ties its ultimate bound to the leader's "
            f"acceleration instead.{model_error}")  # fmt: skip


def baseline_figure(first: dict, path: Path) -> Path:
    """:func:`baseline_panels` written to ``path``."""
    return save_figure(baseline_panels(first), path)


def baseline_panels(first: dict):
    """Leader-velocity estimate errors, coordination errors and forces (x–y norms) of the four
    estimators on paper/noise, seed 0: what each estimate costs in force beside what it buys."""
    fig = new_figure(figsize=(16, 4.2))
    (ax, ax2, ax3) = fig.subplots(1, 3)
    colors = run_colors((*SCHEMES, *BASELINES))
    for scheme in (*SCHEMES, *BASELINES):
        ds = first[("paper/noise", scheme)]
        z = 3 if scheme in SCHEMES else 2  # (the observers over the noisier baselines, which hid them)
        err = per_dof(ds, "leader_velocity_estimate") - per_dof(ds, "coordination_target_velocity")
        err = err.sel(dof=["x", "y"])
        norm = np.sqrt((err**2).sum("dof"))
        part = norm.sel(time=slice(20, None))
        ax.plot(part.time[::4], part[::4], lw=0.8, label=scheme, color=colors[scheme], zorder=z)
        e = per_dof(ds, "follower_position") - per_dof(ds, "coordination_target")
        e = e.sel(dof=["x", "y"], time=slice(20, None))
        ax2.plot(e.time[::4], np.sqrt((e**2).sum("dof"))[::4], lw=0.9, label=scheme, color=colors[scheme], zorder=z)
        tau = per_dof(ds, "tau").sel(dof=["x", "y"], time=slice(20, None))
        ax3.plot(tau.time[::4], np.sqrt((tau**2).sum("dof"))[::4], lw=0.8, label=scheme, color=colors[scheme],
                 zorder=z)
    ax.set(yscale="log", xlabel="time [s]", ylabel="|leader velocity estimate error| (x, y) [m/s]",
           title="velocity estimates")  # fmt: skip
    ax2.set(xlabel="time [s]", ylabel="|coordination error| (x, y) [m]",
            title="coordination error")
    surge, sway = load_scenario("paper/saturation").saturation_limits[:2]
    limit = ax3.axhline(math.hypot(surge, sway), color="0.2", lw=1.0, ls=":", zorder=4,
                        label=f"|({surge:g}, {sway:g})| N:\nboth actuators\nat their limits")  # fmt: skip
    ax3.set(yscale="log", xlabel="time [s]", ylabel="|τ| (surge, sway) [N]",
            title="the force it takes")  # fmt: skip
    # one legend for the panels, beside them: inside, it covered the lines
    handles, labels = ax.get_legend_handles_labels()
    fig.legend([*handles, limit], [*labels, limit.get_label()], loc="outside right center", title="scheme")
    fig.suptitle("paper/noise, seed 0, 20–100 s (after the transient): the paper's observers and the same law fed "
                 "by generic estimators (the wild-point and sampled rows: numbers in the report)", fontsize=10)
    return fig

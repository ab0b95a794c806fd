"""What ``elsync findings`` found, drawn and written: where in the gain space each of the paper's
findings holds, and the report's section on it."""

from __future__ import annotations

import html
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.ticker import FormatStrFormatter, LogLocator, NullFormatter

from elsync.report.figures import new_figure, save_figure


def _label(gain: str) -> str:
    scheme, name = gain.split(".")
    if name == "scale":
        return "dynamic gains' common scale c"
    return f"{scheme} {name} (× paper/theorem4's)"  # (the dynamic ones with the common scale in)


def _top_two(sensitivity: dict[str, float]) -> list[str]:
    ranked = sorted((g for g, v in sensitivity.items() if math.isfinite(v)), key=lambda g: -sensitivity[g])
    fallback = ["kinematic.Kd", "dynamic.Kd"]
    return (ranked + [g for g in fallback if g not in ranked])[:2]


VERDICTS = ((True, "tab:green", "holds"), (False, "tab:red", "fails"), (None, "0.7", "does not apply"))


def shipped_factors(gains: tuple[str, str]) -> tuple[float, float] | None:
    """paper/nominal's gains (the shipped pair) on two of the figure's axes: each a factor of
    paper/theorem4's, one factor on every diagonal entry as the protocol draws them (None: an
    axis that is no gain's factor, the common scale, or gains that are not so drawn)."""
    from elsync.scenario import load_scenario

    nominal, theorem4 = load_scenario("paper/nominal"), load_scenario("paper/theorem4")
    out = []
    for gain in gains:
        scheme, name = gain.split(".")
        if name == "scale":
            return None
        shipped, drawn_about = (np.diag(np.atleast_2d(sc.gains(scheme)[name])) for sc in (nominal, theorem4))
        ratio = shipped / drawn_about
        if not np.allclose(ratio, ratio[0], rtol=1e-9):
            return None
        out.append(float(ratio[0]))
    return out[0], out[1]


def findings_figure(table: pd.DataFrame, answer: dict, path: Path) -> Path:
    """One panel per finding: each pair at its two gains the verdict depends on most (largest
    |Spearman ρ|), green where the finding holds, red where it fails, grey where it does not apply;
    the pair the headline rule picks in this run ringed, and the shipped gains (paper/nominal's)
    starred unless they are that pick. One legend, below the panels (in a panel it hid pairs)."""
    from matplotlib.lines import Line2D

    items = list(answer["findings"].items())
    table = table[table["unmatched"].isna() | (table["unmatched"] == "")]  # the protocol's pairs only
    headline = answer.get("headline") or {}
    chosen = table[table["pair_id"] == headline.get("pair_id")]
    fig = new_figure(figsize=(14, 8.5))
    axes = fig.subplots(2, 3)
    shown: dict[str, Line2D] = {}
    for ax, (scenario, f) in zip(axes.flat, items, strict=False):
        gx, gy = _top_two(f["sensitivity"])
        column = f"{scenario.split('/')[1]}.holds"
        verdict = table[column] if column in table else pd.Series([None] * len(table))
        for value, color, label in VERDICTS:
            sel = verdict.isna() if value is None else (verdict == value)
            if sel.any():
                ax.scatter(table.loc[sel, gx], table.loc[sel, gy], s=14, color=color, alpha=0.8, edgecolors="none")
                shown[label] = Line2D([], [], ls="", marker="o", ms=5, color=color, alpha=0.8, label=label)
        if not chosen.empty:
            ax.scatter(chosen[gx], chosen[gy], s=90, facecolors="none", edgecolors="k", linewidths=1.2)
            label = "the headline rule's pick among these pairs" + (" (shipped)" if headline.get("shipped") else "")
            shown["pick"] = Line2D([], [], ls="", marker="o", ms=9, mfc="none", mec="k", mew=1.2, label=label)
        if not headline.get("shipped") and (at := shipped_factors((gx, gy))) is not None:
            ax.scatter(*at, s=70, marker="*", color="k", zorder=3)
            shown["shipped"] = Line2D([], [], ls="", marker="*", ms=9, color="k", label="the shipped gains "
                                      "(paper/nominal's)")  # fmt: skip
        lo, hi = f["interval95"]
        share = f"{100 * f['fraction']:.0f} % [{100 * lo:.0f}–{100 * hi:.0f}]" if f["pairs"] else "n/a"
        share += f" of {f['pairs']}" + (f" ({int(verdict.isna().sum())} n/a)" if verdict.isna().any() else "")
        rho = ("|ρ| with the verdict: " + ", ".join(
            f"{g.split('.')[0][:3]}. {g.split('.')[1]} {f['sensitivity'][g]:.2f}" for g in (gx, gy))
               if all(math.isfinite(f["sensitivity"].get(g, math.nan)) for g in (gx, gy))
               else "the verdict does not vary: no sensitivity")  # fmt: skip
        ax.set(xscale="log", yscale="log", xlabel=_label(gx), ylabel=_label(gy),
               title=f"{scenario}{' (reconstructed)' if f['reconstructed'] else ''}: holds {share}\n{rho}")  # fmt: skip
        ax.title.set_fontsize(9)
        for axis in (ax.xaxis, ax.yaxis):  # factors at 0.1, 0.3, 1, 3, 10 (minor log labels crowd each other)
            axis.set_major_locator(LogLocator(subs=(1.0, 3.0)))
            axis.set_major_formatter(FormatStrFormatter("%g"))
            axis.set_minor_formatter(NullFormatter())
        ax.grid(alpha=0.3, which="both")
    for ax in list(axes.flat)[len(items):]:
        ax.set_visible(False)
    if shown:  # (no matched pair: nothing to label)
        order = [k for _, _, k in VERDICTS] + ["pick", "shipped"]
        handles = [shown[k] for k in order if k in shown]
        fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=9)
    fig.suptitle(f"The paper's findings on {answer['matched']} gain pairs of the protocol, "
                 f"{answer['protocol_text']} ({answer['samples'] - answer['matched']} drawn pairs could not be "
                 "matched); shares with 95 % Wilson intervals")  # fmt: skip
    return save_figure(fig, path)


def section_html(answer: dict, figure: Path | None, img: Callable[[Path], str]) -> str:
    """The report's section: the protocol, each finding's rule and share, and the figure."""
    rows, window = [], answer.get("window_sensitivity") or {}  # (findings.json of an earlier elsync: none)
    for scenario, f in answer["findings"].items():
        lo, hi = f["interval95"]
        share = (f"{100 * f['fraction']:.0f} % ({f['holds']} of {f['pairs']} matched pairs; 95 %: "
                 f"{100 * lo:.0f}–{100 * hi:.0f} %)" if f["pairs"] else "no pair it applies to")  # fmt: skip
        ranked = sorted(f["sensitivity"].items(), key=lambda kv: -np.nan_to_num(kv[1]))[:2]
        noise = f.get("rho_noise95", math.nan)
        top = ", ".join(f"{g} ({v:.2f})" for g, v in ranked if math.isfinite(v) and not v < noise) or "none above noise"
        thresholds = "; ".join(f"{name} {value}: {100 * shares[scenario]:.0f} %"
                               for name, by in answer.get("threshold_sensitivity", {}).items()
                               for value, shares in by.items() if shares.get(scenario) is not None)  # fmt: skip
        rec = " <i>[reconstructed: the paper's sentence is cut off]</i>" if f["reconstructed"] else ""
        late = window.get("shares", {}).get(scenario)
        rows.append(f"<tr><th>{scenario}</th><td>“{html.escape(f['statement'])}”{rec}</td>"
                    f"<td>{html.escape(f['rule'])}</td><td>{share}</td><td>{f['not_applicable']}</td><td>{top}</td>"
                    f"<td>{thresholds}</td><td>{'—' if late is None else f'{100 * late:.0f} %'}</td></tr>")
    figure_html = img(figure) if figure is not None else ""
    if (h := answer.get("headline")) is not None:
        shipped = ("paper/nominal's gains are this pair's." if h.get("shipped") else
                   "paper/nominal ships another pair: the rule's pick of <code>elsync findings --samples 200 --seeds "
                   "5</code> (its file names it).")  # fmt: skip
        figure_html += (f"<p>The headline rule ({html.escape(h['rule'])}) picks <b>{h['pair_id']}</b> here, ringed "
                        f"in the figure, of {h['candidates']} candidates, {h['dynamic_within_limits']} of them "
                        f"with the dynamic follower within the limits; region {h['region']:.4g} m, nominal force peaks "
                        f"× {h['force_x_limits']['kinematic']:.3g} (kinematic) and × "
                        f"{h['force_x_limits']['dynamic']:.3g} (dynamic) of the limits. {shipped}</p>")  # fmt: skip
    figure_html += _explanations_html(answer.get("explanations", {}))
    return f"""<h2>The findings across the gain space</h2>
<p><code>elsync findings</code> drew {answer['samples']} gain pairs by the protocol
({html.escape(answer['protocol_text'])}): each kinematic gain paper/theorem4's (the gains that pass Theorems 1,
3 and 4) times a factor log-uniform in
{answer['box'][0]:.3g}–{answer['box'][1]:.3g} (draws failing Theorems 1 and 3 drawn again:
{answer['refused_draws']}), the dynamic ones likewise (the family's shape), then all five times one common
scale found by Brent's method for the protocol ({html.escape(answer['protocol_text'])}; {answer['matched']} pairs
matched); each finding
judged on every pair by its rule, {answer['seeds']} seeds for the random cases{_over(answer.get("window"))};
the gains drawn about
paper/theorem4's (a gains file of <code>elsync paper</code> does not move them). Sensitivity: |Spearman ρ| of the
verdict with each gain factor.</p>
<table><tr><th>case</th><th>the paper</th><th>rule</th><th>holds on</th><th>not applicable</th>
<th>turns on (|ρ| above its 95 % noise level)</th><th>share with one threshold moved</th>
<th>share with the window's second half</th></tr>{''.join(rows)}</table>
{_window_note(window, answer.get("window"))}
{_converged_note(answer.get("converged"), answer.get("headline"))}
{figure_html}"""


def _over(span: list[float] | None) -> str:
    if span is None:
        return ""
    return f", every run (the match's too) measured over the steady window {span[0]:g}–{span[1]:g} s"


def _window_note(window: dict, span: list[float] | None) -> str:
    """What the last column is, and how matched the pairs are over the window's second half
    (``span``: the window the runs were measured over, None: the scenarios' own)."""
    from elsync.scenario import load_scenario

    if not window:
        return ""
    lo, hi = span or load_scenario("paper/nominal").window
    spread = window.get("nominal_late_dynamic_over_kinematic")
    matched = ("" if spread is None else
               f" Matched over the whole window, the pairs' nominal regions over its second half are dynamic over "
               f"kinematic × {spread['median']:.3g} (median; 5–95 %: {spread['p05']:.3g}–{spread['p95']:.3g}, "
               f"{spread['pairs']} pairs; × 1 would be the protocol's “about the same size” there too).")  # fmt: skip
    return (f"<p>The last column: each rule judged again with the error regions of the steady window's second half "
            f"({lo + (hi - lo) / 2:g}–{hi:g} s, not {lo:g}–{hi:g} s), where an error still converging as the window "
            f"opens has reached what it converges to (the report's “The steady window” does the same for the "
            f"headline gains).{matched}</p>")


def _converged_note(converged: dict | None, chosen: dict | None) -> str:
    """Each finding on the pairs whose nominal errors have both converged by the window's start,
    and whether the headline pair's dynamic one has (None: a findings.json of an earlier elsync)."""
    if not converged:
        return ""
    shares = "; ".join(f"{scenario}: {100 * f['fraction']:.0f} % ({f['holds']} of {f['pairs']}; 95 %: "
                       f"{100 * f['interval95'][0]:.0f}–{100 * f['interval95'][1]:.0f} %)"
                       for scenario, f in converged["findings"].items() if f["pairs"])  # fmt: skip
    head = ""
    if chosen and math.isfinite(ratio := (chosen.get("late_over_region") or {}).get("dynamic", math.nan)):
        state = "has converged" if ratio >= converged["threshold"] else "is still converging"
        head = (f" The headline pair's dynamic nominal error {state} as the window opens (its region over the "
                f"second half × {ratio:.3g} the whole window's).")
    return (f"<p>The protocol taken at its word, both schemes converged to their regions: of the {converged['of']} "
            f"judged pairs, {converged['pairs']} have both nominal errors converged by the window's start (the "
            f"region over its second half at least {converged['threshold']:g} × the whole window's; in the others "
            f"an error, the dynamic one mostly, is still converging and its region is its transient's tail, or "
            f"is not finite). On those: "
            f"{shares or 'no finding applies'}.{head}</p>")


def _explanations_html(explained: dict) -> str:
    """Why: the current taken apart, and saturation against the nominal force peak."""
    parts = []
    titles = {"current": ("Why the current hurts the dynamic scheme, measured", "paper/current's current (eq. 62)"),
              "model-error": ("The model error taken apart", "paper/model-error's two errors of the control model"),
              "force": ("The force taken apart, and ten times as strong", "paper/force's force (eq. 63)")}
    for key, (title, what) in titles.items():
        if not (rows := explained.get(key)):
            continue
        body = "".join(f"<tr><td>{html.escape(r['part'])}</td><td>{r['scheme']}</td><td>× {r['shipped']:.3g}</td>"
                       f"<td>× {r['pairs_median']:.3g} ({r['pairs_min']:.3g}–{r['pairs_max']:.3g}, {r['pairs']} pairs)"
                       "</td></tr>" for r in rows)  # fmt: skip
        parts.append(f"<h3>{title}</h3><p>{what} taken apart, each part run alone; the error region as a multiple "
                     "of the same gains' nominal one (seed 0), with the shipped (headline) gains and over the first "
                     "matched pairs:</p>"
                     "<table><tr><th>part</th><th>scheme</th><th>shipped gains</th><th>pairs: median (range)</th></tr>"
                     f"{body}</table>")  # fmt: skip
    if sat := explained.get("saturation"):
        def side(n: int, ratio: float, where: str) -> str:
            return f"{n} pairs {where} (median ratio × {ratio:.3g})" if n else f"no pair {where}"

        items = "".join(
            f"<li>{scheme}: over {v['pairs']} pairs, rank correlation of the settling-time ratio with the nominal "
            f"force peak over the limits ρ = {v['spearman']:.2f}; "
            f"{side(v['within_limits'], v['median_ratio_within'], 'within the limits')}, "
            f"{side(v['pairs'] - v['within_limits'], v['median_ratio_beyond'], 'beyond them')}</li>"
            for scheme, v in sat.items())  # fmt: skip
        parts.append("<h3>Saturation against the nominal force peak</h3><p>How much the limits lengthen the "
                     f"transient, against how far the nominal run's force exceeds them:</p><ul>{items}</ul>")
    return "".join(parts)

"""The Markdown table of aggregates: what a user reads first, in the terminal and in results.md."""

from __future__ import annotations

from typing import Any

from uwloc.eval.metrics import STALL_TIMEOUT_RATE, stalls

HEADER = ("setting", "planner", "n", "success [95% CI]", "failure", "ledger", "timeout",
          "localizations (sd)", "steps", "risk c_hat", "decision ms (median / p99)")
TABLE_NOTE = (
    "risk c_hat: 'holds' when the 95% upper bound of the failure rate is within c_hat, "
    "'violated' when its 95% lower bound exceeds c_hat, else 'unclear'; (x%) is the confidence "
    "that the failure rate is within c_hat (one-sided exact binomial test). Failure = collision, "
    "leaving the area or missing the goal; timeouts are counted apart. ledger: the failure rate "
    "the filter predicted (mean over episodes of the p_hat summed over the moves made), '!' where "
    "it disagrees with the measured failure beyond their paired 95% interval. 'infeasible (floor "
    "x)': c_hat lies below the 95% interval of the failure of static:1 (localize before every "
    "move) on the same seeds, so no planner can keep it there. timeout '!': more than "
    f"{100 * STALL_TIMEOUT_RATE:g}% of episodes ran out of steps: the planner stalls. "
    "decision ms: the planner's time per decision; where episodes ran together on the vector "
    "env (planners acting on observations alone, unless --per-episode) it is each env's share "
    "of one batched call, not one robot's latency."
)


def constraint_text(agg: dict[str, Any]) -> str:
    """E.g. ``0.4: holds (99.9%)``: the verdict and the confidence that the budget is met;
    ``, infeasible (floor 0.24)`` where the map's floor lies above c_hat."""
    text = (f"{agg['c_hat']:g}: {agg['constraint_verdict']} "
            f"({100 * agg['constraint_confidence']:.1f}%)")
    if agg.get("budget_feasible") is False:
        text += f", infeasible (floor {agg['floor_failure_rate']:.2f})"
    return text


def ledger_text(agg: dict[str, Any]) -> str:
    """E.g. ``0.24`` or ``0.31 !`` (the ledger disagrees with the measured failure)."""
    predicted = agg.get("predicted_failure_rate")
    if predicted is None or predicted != predicted:  # older rows without the ledger
        return "-"
    return f"{predicted:.2f}" + (" !" if agg.get("ledger_flag") == "disagree" else "")


def _row(agg: dict[str, Any]) -> tuple[str, ...]:
    lo, hi = agg["success_ci95"]
    return (
        agg["setting"],
        agg["spec"],
        str(agg["episodes"]),
        f"{agg['success_rate']:.2f} [{lo:.2f}, {hi:.2f}]",
        f"{agg['failure_rate']:.2f}",
        ledger_text(agg),
        f"{agg['timeout_rate']:.2f}" + (" !" if stalls(agg["timeout_rate"]) else ""),
        f"{agg['mean_localizations']:.1f} ({agg['std_localizations']:.1f})",
        f"{agg['mean_steps']:.1f}",
        constraint_text(agg),
        f"{agg['decision_ms_median']:.3g} / {agg['decision_ms_p99']:.3g}",
    )


def markdown_table(aggregates: list[dict[str, Any]], header: tuple[str, ...] = HEADER) -> str:
    """A padded GitHub-style table, one line per aggregate in the given order."""
    body = [_row(a) for a in aggregates]
    widths = [max(len(h), *(len(r[i]) for r in body)) for i, h in enumerate(header)]

    def line(cells: tuple[str, ...]) -> str:
        return "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)) + " |"

    rule = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    return "\n".join([line(header), rule, *(line(r) for r in body)])

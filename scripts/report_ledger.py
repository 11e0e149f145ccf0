"""The risk ledger and each map's floor from an evaluation's results.json, as a Markdown table.

    uwloc eval --planners tp:0.02,m3xl,riskrl \\
        --maps train,chesapeake,st_thomas,gen:2000,gen:2001,gen:2003 --episodes 200 \\
        --workers 2 --out results/ledger --record-episodes none --no-plots
    python scripts/report_ledger.py results/ledger

Per map and planner: measured failure [95 % Wilson], the ledger's prediction (mean final
``risk_spent``), their paired gap [95 %] and its flag, and the map's floor (static:1).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path, help="an eval output folder")
    args = parser.parse_args()
    doc = json.loads((args.results / "results.json").read_text())
    print("| map | planner | n | failure [95%] | ledger | gap [95%] | flag | floor |")
    print("|---|---|---|---|---|---|---|---|")
    for a in doc["aggregates"]:
        lo, hi = a["failure_ci95"]
        glo, ghi = a["ledger_gap_ci95"]
        floor = a.get("floor_failure_rate")
        print(f"| {a['setting']} | {a['spec']} | {a['episodes']} | {a['failure_rate']:.3f} "
              f"[{lo:.2f}, {hi:.2f}] | {a['predicted_failure_rate']:.3f} | "
              f"{a['ledger_gap']:+.3f} [{glo:+.2f}, {ghi:+.2f}] | {a['ledger_flag']} | "
              f"{'-' if floor is None else f'{floor:.3f}'} |")


if __name__ == "__main__":
    main()

"""One column per sweep run folder ``runs/issue25/RUN`` (successes, drops in brackets), the
rows issue 25's conditions:

    python docs/experiments/issue25/columns.py old-1000 cone-1000 cone-1000-prescott
"""

import sys

from table import ORDER, cell, load  # the A/B table's loader and cell (same folder)

runs = sys.argv[1:]
results = [load(run) for run in runs]
print("| condition | " + " | ".join(runs) + " |")
print("|---|" + "---:|" * len(runs))
for condition in ORDER:
    print(f"| {condition} | " + " | ".join(cell(r.get(condition, [])) for r in results) + " |")

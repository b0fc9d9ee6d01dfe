"""The A/B table of docs/robustness.md (issue 25) from the sweeps' run folders
``runs/issue25/{old,AFTER}-{1000,9100}[-prescott]``:

    python docs/experiments/issue25/table.py AFTER
"""

import collections
import json
import sys

ORDER = (
    "noise_x3", "mass_200g", "mu_0.3", "cylinder", "paper", "noise_x2", "mass_+100%", "mu_0.7",
    "cylinder_along", "spikes_5N",
)  # fmt: skip
COLUMNS = (("1000", ""), ("9100", ""), ("1000", "-prescott"), ("9100", "-prescott"))


def load(run: str) -> dict:
    results = collections.defaultdict(list)
    try:
        with open(f"runs/issue25/{run}/results.jsonl") as f:
            for line in f:
                record = json.loads(line)
                if record.get("result"):
                    results[record["condition"]].append(record["result"])
    except FileNotFoundError:
        pass
    return results


def cell(results: list) -> str:
    if not results:
        return "–"
    held = sum(r["success"] for r in results)
    drops = sum(r["dropped"] for r in results)
    return f"{held}/{len(results)}" + (f" ({drops} dr.)" if drops else "")


def main(after: str) -> None:
    heads = [f"{s} {'Prescott' if k else 'native'}" for s, k in COLUMNS]
    print("| condition | " + " | ".join(heads) + " | all four |")
    print("|---|" + "---:|" * (len(COLUMNS) + 1))
    for condition in ORDER:
        cells, before_all, after_all = [], [], []
        for s, k in COLUMNS:
            before = load(f"old-{s}{k}").get(condition, [])
            now = load(f"{after}-{s}{k}").get(condition, [])
            cells.append(f"{cell(before)} → {cell(now)}")
            before_all += before
            after_all += now
        row = " | ".join(cells)
        print(f"| {condition} | {row} | {cell(before_all)} → {cell(after_all)} |")


if __name__ == "__main__":
    main(sys.argv[1])

"""The A/B table of docs/robustness.md (issue 25) from the sweeps' run folders
``runs/issue25/{old,AFTER}-{1000,9100}[-prescott]``:

    python docs/experiments/issue25/table.py AFTER
    python docs/experiments/issue25/table.py AFTER --before fig5_trial --dir /work/runs25 \
        --sets 1000,2000,35833

(``--dir``: the folder of the run folders, ``runs/issue25`` by default; ``--before``: the
reference's name, ``old``; ``--sets``: the first seeds, ``1000,9100``; each set natively and
``-prescott``.)
"""

import argparse
import collections
import json

ORDER = (
    "noise_x3", "mass_200g", "mu_0.3", "cylinder", "paper", "noise_x2", "mass_+100%", "mu_0.7",
    "cylinder_along", "spikes_5N",
)  # fmt: skip


def load(run: str, folder: str = "runs/issue25") -> dict:
    results = collections.defaultdict(list)
    try:
        with open(f"{folder}/{run}/results.jsonl") as f:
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


def main(after: str, before: str, folder: str, sets: list[str]) -> None:
    columns = [(s, k) for k in ("", "-prescott") for s in sets]
    heads = [f"{s} {'Prescott' if k else 'native'}" for s, k in columns]
    print("| condition | " + " | ".join(heads) + " | all |")
    print("|---|" + "---:|" * (len(columns) + 1))
    for condition in ORDER:
        cells, before_all, after_all = [], [], []
        for s, k in columns:
            then = load(f"{before}-{s}{k}", folder).get(condition, [])
            now = load(f"{after}-{s}{k}", folder).get(condition, [])
            cells.append(f"{cell(then)} → {cell(now)}")
            before_all += then
            after_all += now
        row = " | ".join(cells)
        print(f"| {condition} | {row} | {cell(before_all)} → {cell(after_all)} |")


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("after")
    parser.add_argument("--before", default="old")
    parser.add_argument("--dir", default="runs/issue25")
    parser.add_argument("--sets", default="1000,9100")
    args = parser.parse_args()
    main(args.after, args.before, args.dir, args.sets.split(","))

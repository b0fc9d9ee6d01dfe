"""Kinematics benchmark: one ``update(q)`` plus the contact Jacobians and manipulabilities.

Rows are named by hand first: ``shadow/update+4-contact-jacobians`` times what one control cycle
asks of the hand model with four fingers in contact (T, F, M, R): forward kinematics and joint
Jacobians once, then the four contact-point Jacobians and manipulabilities in one batched pass.
Inputs change every call (a new q and contact points drawn beforehand), as in a control loop.

Run: ``handctl bench kinematics [--json FILE] [--n N]``.
"""

from __future__ import annotations

import numpy as np

from handctl.benchmarks.common import print_table, report, time_call, write_json
from handctl.cli.args import file_path, integer, standalone
from handctl.model.hand import load_hand

CONTACT_FINGERS = ("th", "ff", "mf", "rf")


def _rows(hand_name: str, n: int, rng: np.random.Generator) -> list:
    hand = load_hand(hand_name)
    rows = hand.finger_indices(CONTACT_FINGERS)
    cfg = hand.configuration()
    pool = 64
    qs = [hand.random_q(rng) for _ in range(pool)]
    contacts = []
    for q in qs:
        cfg.update(q)
        tips = cfg.tip_positions()
        contacts.append(tips[rows] + rng.normal(scale=0.005, size=(len(rows), 3)))
    counter = iter(range(10**9))

    def cycle():
        k = next(counter) % pool
        cfg.update(qs[k])
        return cfg.contact_kinematics(contacts[k], rows)

    def update_only():
        cfg.update(qs[next(counter) % pool])

    name = f"{hand_name}/update+{len(CONTACT_FINGERS)}-contact-jacobians"
    return [
        time_call(name, cycle, n=n),
        time_call(f"{hand_name}/update", update_only, n=n),
        time_call(
            f"{hand_name}/point-jacobian(1 finger, full nv)",
            lambda: cfg.point_jacobian("ff"),
            n=n,
        ),
    ]


def add_arguments(parser) -> None:
    """The options of ``handctl bench kinematics``."""
    parser.add_argument("--json", type=file_path, metavar="FILE", help="write the report to FILE")
    parser.add_argument("--n", type=integer(1, 10**7), default=20000, help="timed calls per row")


def run(argv: list[str] | None = None):
    """``handctl bench kinematics`` with the options ``argv``."""
    return main(standalone("handctl bench kinematics", __doc__, add_arguments).parse_args(argv))


def main(args):
    rng = np.random.default_rng(0)
    results = _rows("shadow", args.n, rng) + _rows("allegro", args.n, rng)
    by_name = {r.name: r for r in results}
    ratios = {
        "shadow/allegro update+4-contact-jacobians": by_name[
            "shadow/update+4-contact-jacobians"
        ].median_us
        / by_name["allegro/update+4-contact-jacobians"].median_us
    }
    data = report("kinematics", results, ratios, target={"shadow/update+4-contact-jacobians": 15.0})
    print_table(results, ratios)
    if args.json:
        write_json(data, args.json)
    return data


if __name__ == "__main__":
    run()

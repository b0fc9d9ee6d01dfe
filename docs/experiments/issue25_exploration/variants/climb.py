# ruff: noqa: F821 (variant is defined by ../variants.py, which runs this file)
# issue 25, the climb (docs/exploration.md "Fourth round"): the setting before (gain 0.05, no
# cap, no delay) and the gain / speed-cap / delay variants, on the tuning seeds 0-49. The
# table's rows were run in four groups (cur; g15c15, g20c15; g15c10, g15c08, g10c10, g20c08;
# the three with a delay); a seed's run does not depend on the other variants beside it
before = dict(gain=0.05, max_speed=0.0, value_delay=0)
VARIANTS = {
    "cur": variant(**before),
    "g15c15": variant(gain=0.15, max_speed=0.015, value_delay=0),
    "g20c15": variant(gain=0.20, max_speed=0.015, value_delay=0),
    "g15c10": variant(gain=0.15, max_speed=0.010, value_delay=0),
    "g15c08": variant(gain=0.15, max_speed=0.008, value_delay=0),
    "g10c10": variant(gain=0.10, max_speed=0.010, value_delay=0),
    "g20c08": variant(gain=0.20, max_speed=0.008, value_delay=0),
    "g20c08d20": variant(gain=0.20, max_speed=0.008, value_delay=20),
    "g15c15d20": variant(gain=0.15, max_speed=0.015, value_delay=20),
    "g20c08d10": variant(gain=0.20, max_speed=0.008, value_delay=10),  # kept
}

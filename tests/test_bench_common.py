"""The benchmarks' timing helpers."""

import time

from handctl.benchmarks.common import time_calls_interleaved


def test_interleaved_timing_takes_turns_and_keeps_each_calls_own_time():
    order = []

    def fast():
        order.append("fast")

    def slow():
        order.append("slow")
        time.sleep(0.002)

    fast_t, slow_t = time_calls_interleaved({"fast": fast, "slow": slow}, n=20, warmup=2)
    assert (fast_t.name, slow_t.name) == ("fast", "slow")
    assert fast_t.n == slow_t.n == 20
    # turns: warm-up and timed calls alternate, one of each at a time
    assert order == ["fast", "slow"] * 22
    assert slow_t.median_us >= 2000.0  # its own 2 ms sleep (sleep never returns early)
    assert slow_t.p95_us >= slow_t.median_us

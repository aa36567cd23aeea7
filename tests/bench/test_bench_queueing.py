"""bench/queueing.py: closed-loop clients queueing for the cores, against what queueing theory says."""

import numpy as np
import pytest

from bench.queueing import closed_loop_latencies


def test_one_client_on_one_core_waits_for_its_own_plans_only():
    demands = np.array([1.0, 3.0, 2.0])
    assert closed_loop_latencies(demands, 1, 1, 4, 6).tolist() == pytest.approx([1.0, 3.0, 2.0, 1.0, 3.0, 2.0])


@pytest.mark.parametrize("threads", [2, 4, 8])
def test_equal_plans_wait_clients_over_cores_times_their_cpu(threads):
    # Little's law at saturation: 8 clients, 2 cores busy, 2 / d plans per ms: 8 / (2 / d) = 4 d
    latencies = closed_loop_latencies(np.full(10, 5.0), 8, 2, threads, 400)
    assert np.mean(latencies[80:]) == pytest.approx(20.0)


def test_a_long_plan_shares_the_cores_with_the_short_ones():
    demands = np.array([40.0, 1.0, 1.0, 1.0])  # client k takes demands k, k + 4, ...: client 0 always the long one
    latencies = closed_loop_latencies(demands, 4, 2, 4, 200)
    # four plans always in service on 2 cores, each at half a core: a short one 2 ms (not 41 ms
    # behind the long one, as in a FIFO on one thread), the long one 80 ms
    assert np.median(latencies) == pytest.approx(2.0) and latencies.max() == pytest.approx(80.0)


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError):
        closed_loop_latencies(np.array([]), 8, 2, 4, 10)

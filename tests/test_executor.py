"""The executor: the same results, in the same order, on one process, local workers and Dask."""

import math

import distributed
import pytest

from tsmsim.executor import run_tasks


def _square(x: int) -> int:
    return x * x


def _fail_on_three(x: int) -> int:
    if x == 3:
        raise RuntimeError("task 3 failed")
    return x


@pytest.mark.parametrize("workers", [1, 2])
def test_results_come_back_in_item_order(workers):
    assert list(run_tasks(_square, range(9), workers=workers)) == [(i, i * i) for i in range(9)]


def test_unordered_results_are_the_same_set():
    got = dict(run_tasks(_square, range(9), workers=2, ordered=False))
    assert got == {i: i * i for i in range(9)}


def test_items_are_consumed_lazily():
    def items():
        for i in range(1000):
            yield i
    runs = run_tasks(math.sqrt, items(), workers=1)
    assert next(runs) == (0, 0.0)


@pytest.mark.parametrize("workers", [1, 2])
def test_a_failing_task_raises_at_its_turn(workers):
    seen = []
    with pytest.raises(RuntimeError, match="task 3 failed"):
        for index, value in run_tasks(_fail_on_three, range(6), workers=workers):
            seen.append(index)
    assert seen == [0, 1, 2]


@pytest.mark.parametrize("workers", [0, -1, 1.5, True])
def test_bad_worker_counts_are_refused(workers):
    with pytest.raises(ValueError, match="workers must be an integer >= 1"):
        list(run_tasks(_square, range(3), workers=workers))


def test_dask_cluster_gives_the_same_results():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        got = list(run_tasks(_square, range(9), scheduler=cluster.scheduler_address))
    assert got == [(i, i * i) for i in range(9)]


@pytest.mark.thorough
def test_an_unreachable_scheduler_is_named():
    with pytest.raises(ValueError, match="cannot reach the Dask scheduler at 'tcp://127.0.0.1:1'"):
        list(run_tasks(_square, range(3), scheduler="tcp://127.0.0.1:1"))

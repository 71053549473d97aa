"""Shared test helpers. The core is imported without any ROS runtime."""

from __future__ import annotations

import os

import pytest

# Any ROS process a test starts stays on loopback with its own domain.
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

#: Test modules that start node processes. Each of their tests gets one rerun, which pytest
#: counts and prints ("N rerun"), so that a rerun is never silent. Kept for a rare node
#: hang (exit code 1 from the liveness watchdog, about once in 400 node tests of a
#: fresh-clone CI run): nodes stopped by a signal skip the teardown that fits
#: its backtraces (``spin._exit_now``), but the hang was not reproduced with
#: ``scripts/stress_nodes.py`` before that change, so the change is not shown to remove
#: it; docs/benchmarks.md ("Tests under load") has the figures and the command to measure.
NODE_PROCESS_MODULES = frozenset({
    "test_colcon", "test_experiment", "test_experiment_realtime", "test_faults",
    "test_jump_nodes", "test_nodes_lockstep", "test_offset_free", "test_offset_free_nodes",
    "test_realtime",
    "test_realtime_latest", "test_replay", "test_tuning", "test_bag_readers",
    "test_node_classes", "test_matching", "test_trace"})


def pytest_collection_modifyitems(config, items):
    import pytest

    for item in items:
        if item.module.__name__ in NODE_PROCESS_MODULES:
            item.add_marker(pytest.mark.flaky(reruns=1, reruns_delay=2))


#: (test id, the first failure's last lines) of every test that was rerun.
RERUNS: list[tuple[str, str]] = []


def pytest_runtest_logreport(report):
    if report.outcome == "rerun":
        text = (report.longreprtext or "").strip().splitlines()
        RERUNS.append((report.nodeid, "\n".join(text[-12:])))


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """Why each rerun test failed the first time; the fault-injection table: what was
    tried, what happened, what was lost."""
    if RERUNS:
        terminalreporter.section("first failures of the rerun tests")
        for nodeid, text in RERUNS:
            terminalreporter.write_line(f"{nodeid}:")
            for line in text.splitlines():
                terminalreporter.write_line(f"    {line}")
    try:
        from rosproc import FAULTS
    except ImportError:
        return
    if not FAULTS:
        return
    tr = terminalreporter
    tr.section("fault injection")
    w = [max(len(r[i]) for r in FAULTS + [("group", "input / fault", "outcome", "lost")])
         for i in range(4)]
    head = ("group", "input / fault", "outcome", "lost before fault")
    tr.write_line("  ".join(h.ljust(n) for h, n in zip(head, w)))
    for row in FAULTS:
        tr.write_line("  ".join(c.ljust(n) for c, n in zip(row, w)))


@pytest.fixture(autouse=True)
def _every_bag_reads_with_every_reader(request):
    """After each test, every bag it recorded under its ``tmp_path`` must decode with
    rosbags and the third-party MCAP readers, its log times within the run
    (``bagcheck.check_bag``)."""
    yield
    tmp = request.node.funcargs.get("tmp_path")
    if tmp is None:
        return
    from bagcheck import bags_under, check_bag

    for bag in bags_under(tmp):
        check_bag(bag)

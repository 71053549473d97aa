"""``mmtla-sim tables``: a run over another horizon shows no thesis figures, and a long
command shows a progress bar with the time left on a terminal (and only there)."""

from __future__ import annotations

import fcntl
import json
import os
import pty
import re
import struct
import subprocess
import sys
import termios
from pathlib import Path

BIN = Path(sys.executable).parent
#: tqdm's bar: runs done of the total, [elapsed<remaining (the ETA), rate]
BAR = re.compile(r"mmtla-sim: +\d+%\|.*\| *(\d+)/(\d+) \[\d\d:\d\d<\d\d:\d\d")


def _siso_schemes() -> int:
    """Runs of ``mmtla-sim tables``: the schemes of the four SISO cases."""
    from mmtla_control.scenario import load_scenario, resolve_scenario
    from mmtla_control.tools.sim_cli import TABLES

    return sum(len(load_scenario(resolve_scenario(n)).schemes) for n in TABLES["siso"])


def test_a_horizon_other_than_the_scenarios_shows_no_thesis_figures(tmp_path):
    out = tmp_path / "siso.json"
    p = subprocess.run([str(BIN / "mmtla-sim"), "tables", "--horizon", "0.5", "--json",
                        str(out)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    rows = json.loads(out.read_text())
    assert len(rows) == _siso_schemes()  # one row per scheme of the four cases
    assert all(r["thesis"] is None for r in rows), [r["label"] for r in rows if r["thesis"]]
    # the printed tables: our figures, no thesis figure beside them (case 3.1's M_p 5.16)
    assert "5.16" not in p.stdout
    assert not BAR.search(p.stderr)  # stderr is not a terminal: no bar


def test_tables_show_a_progress_bar_with_the_time_left_on_a_terminal(tmp_path):
    master, slave = pty.openpty()
    # a terminal of 40 x 120 characters (a new pty has 0 columns: tqdm would draw nothing)
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))
    p = subprocess.Popen([str(BIN / "mmtla-sim"), "tables", "--horizon", "0.5", "--json",
                          str(tmp_path / "siso.json")], stdout=subprocess.DEVNULL,
                         stderr=slave)
    os.close(slave)
    seen = b""
    while True:  # until the program closes its end of the terminal
        try:
            chunk = os.read(master, 4096)
        except OSError:  # EIO: no writer left
            break
        if not chunk:
            break
        seen += chunk
    os.close(master)
    assert p.wait(600) == 0
    bars = [tuple(map(int, m.groups())) for m in BAR.finditer(seen.decode(errors="replace"))]
    assert bars, seen[-2000:]
    n = _siso_schemes()  # one run per scheme and case
    assert {total for _, total in bars} == {n}
    # it counts up (tqdm redraws at most every mininterval: the last counts may not show)
    done = [d for d, _ in bars]
    assert done == sorted(done) and 0 < max(done) <= n

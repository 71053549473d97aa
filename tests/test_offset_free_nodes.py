"""Offset-free MMTLA over the node suite where issue 14 asks for it: ``mmtla-experiment
--scheme mmtla_offset_free`` on the TRMS at lab fidelity and on ``trms_faults``, lockstep
equal to the in-process run to 1e-9."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosproc import ros_env

pytest.importorskip("rclpy")

BIN = Path(sys.executable).parent
STEPS = 600


def _variant(tmp_path: Path, base: str, **changes) -> Path:
    """``base`` cut to STEPS control periods with only the offset-free row (a shorter
    scenario, not ``--horizon``: the lab fidelity's pre-drawn noise then has the same
    length in both runs)."""
    import yaml

    from mmtla_control.scenario import resolve_scenario

    d = yaml.safe_load(Path(resolve_scenario(base)).read_text())
    d["name"] = f"{base}_short"
    d["horizon"] = STEPS * d["control_period"]
    d["plant"].update(changes)
    d["schemes"] = [s for s in d["schemes"] if s["name"] == "mmtla_offset_free"]
    d.pop("thesis", None)  # a cut run has no thesis figures
    f = tmp_path / f"{base}_short.yaml"
    f.write_text(yaml.safe_dump(d, sort_keys=False))
    return f


def _in_process(path: Path, fidelity: str):
    from mmtla_control.core.loop import simulate_mimo
    from mmtla_control.runner import build_parts
    from mmtla_control.scenario import load_scenario
    from trms_sim import make_plant

    scn = load_scenario(path)
    parts = build_parts(scn, scn.schemes[0])
    return simulate_mimo(make_plant(scn, fidelity), parts.scheme, parts.controller,
                         parts.reference, parts.order, scn.horizon, scn.control_period,
                         parts.observer, scn.ekf.get("theta", "nominal"), parts.nominal,
                         record_every=1, freeze_when_saturated=scn.freeze_when_saturated,
                         outputs=parts.outputs)


@pytest.mark.parametrize("base,fidelity,changes", [
    # lab fidelity: lead-lag cross reaction, saturation, quantization, noise, delay, stops
    ("trms_step", "lab", {}),
    # trms_faults with its events moved into the short run: the tail rotor loses 30 % of
    # its gain at 0.2 s, the pitch encoder sticks over [0.4, 0.45) s
    ("trms_faults", "thesis", {"changes": [{"t": 0.2, "scale": {"kt": 0.7}}],
                               "faults": [{"t": 0.4, "stuck": "pitch", "duration": 0.05}]}),
], ids=["trms_step-lab", "trms_faults"])
def test_offset_free_experiment_is_lockstep_equal_to_the_in_process_run(
        tmp_path, base, fidelity, changes):
    from mmtla_control.tools.score import read_bag

    scn_file = _variant(tmp_path, base, **changes)
    ref = _in_process(scn_file, fidelity)
    out = tmp_path / "exp"
    proc = subprocess.run(
        [str(BIN / "mmtla-experiment"), "--plant", "trms", "--scenario", str(scn_file),
         "--scheme", "mmtla_offset_free", "--fidelity", fidelity, "--out", str(out),
         "--no-progress"],
        env=ros_env(40 + os.getpid() % 20), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    b = read_bag(out / "mmtla_offset_free" / "bag")
    cmd, ths = b["cmd"]["data"], b["theta_s"]["data"]
    assert [int(s) for s in cmd[:, 0]] == list(range(STEPS))
    m, p = ref.u.shape[1], ref.theta_c.shape[1]
    # the commands moved with the fault (else the equality would not cover it)
    assert np.ptp(ref.u[:, 1]) > 0.1
    # the same doubles through the same functions in the same order: as for the golden
    # files, 1e-9 leaves room only for a reordered floating-point sum
    np.testing.assert_allclose(cmd[:, 1:1 + m], ref.u, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ths[:, 1:1 + p], ref.theta_c, rtol=0, atol=1e-9)

"""Across processes over udp_multicast in a private network namespace (`unshare -n`).

`dampwatch run --interface udp_multicast` receives what python-can's own
`python -m can.player -i udp_multicast -c 239.74.163.2 LOG` plays from a candump log, in
real time (about 50 s); SIGTERM then makes it flush and exit 0. Needs root.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml

from service.canio.logs import write_candump
from tests.integration.integration_frames import worn_damper_frames

pytestmark = [pytest.mark.netns, pytest.mark.slow]
GROUP = "239.74.163.2"


def _can_unshare() -> str | None:
    if os.geteuid() != 0:
        return "needs root to create a private network namespace"
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return "needs unshare and ip (util-linux, iproute2)"
    r = subprocess.run(["unshare", "-n", "true"], capture_output=True)
    if r.returncode != 0:
        return f"unshare -n failed: {r.stderr.decode().strip()}"
    try:
        import msgpack  # noqa: F401  python-can's udp_multicast interface needs it
    except ImportError:
        return "python-can's udp_multicast interface needs msgpack (pip install msgpack)"
    return None


@pytest.mark.skipif(_can_unshare() is not None, reason=str(_can_unshare()))
def test_run_receives_can_player_over_udp_multicast(tmp_path: Path) -> None:
    frames, _ = worn_damper_frames(60.0)
    log = tmp_path / "worn.log"
    write_candump(log, frames)
    repo = Path(__file__).resolve().parents[2]
    cfg = yaml.safe_load((repo / "config" / "default.yaml").read_text())
    cfg["window"].update(length_s=30.0, hop_s=5.0, buffer_s=30.0)
    cfg["can"]["dbc"] = str(repo / "dbc" / "dampwatch.dbc")
    (tmp_path / "cfg").mkdir()
    cfg_path = tmp_path / "cfg" / "test.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "out.jsonl"
    py = sys.executable
    script = textwrap.dedent(f"""
        set -e
        ip link set lo up
        ip link set lo multicast on
        ip route add 239.0.0.0/8 dev lo
        {py} -m service run --config {cfg_path} --interface udp_multicast --channel {GROUP} --health \
            > {out} 2> {tmp_path}/run.err &
        RUN=$!
        sleep 3
        {py} -m can.player -i udp_multicast -c {GROUP} {log} > /dev/null
        sleep 1
        kill -TERM $RUN
        wait $RUN
        echo "run exit $?"
    """)
    r = subprocess.run(["unshare", "-n", "bash", "-c", script], capture_output=True, text=True, cwd=repo,
                       timeout=180)
    err = (tmp_path / "run.err").read_text() if (tmp_path / "run.err").exists() else ""
    assert r.returncode == 0 and "run exit 0" in r.stdout, (r.stdout, r.stderr, err)
    lines = [json.loads(x) for x in out.read_text().splitlines() if x.strip()]
    lines, healths = [x for x in lines if x["type"] != "health"], [x for x in lines if x["type"] == "health"]
    windows = [x for x in lines if x["type"] == "window"]
    alarms = [x for x in lines if x["type"] == "alarm"]
    assert len(windows) >= 2, (lines, err)
    # can.player paces frames from Python: on an overloaded machine its stalls look like
    # node resets to the clock recovery and windows get flagged (missing samples) -- allowed;
    # a wrong verdict is not: every window is "low" or invalid with a reason.
    detail = [(w["status"], w["zeta2"], w["reasons"], w["missing_fraction"]) for w in windows] + healths[-1:]
    assert all(w["status"] == "low" or (w["status"] == "invalid" and w["reasons"]) for w in windows), detail
    raised = [a["kind"] for a in alarms if a["state"] == "raised"]
    assert "high_damping" not in raised, detail
    valid = [w for w in windows if w["status"] == "low"]
    if len(valid) >= 3:
        assert "low_damping" in raised, detail
    assert healths and healths[-1]["frames"] >= 0.98 * len(frames), healths[-1:]

"""The CAN contract's windows on the layout tests' signal, simulated once per session."""

from __future__ import annotations

import pytest

from tests.canio.layout_dbcs import simulate_and_replay


@pytest.fixture(scope="session")
def contract_zeta2(tmp_path_factory: pytest.TempPathFactory) -> dict[float, float]:
    """ζ2 of the CAN contract's windows, by window end."""
    _, sim, rep = simulate_and_replay(tmp_path_factory.mktemp("contract"), None)
    assert sim.code == 0 and rep.code == 0, rep.err
    zeta2 = {float(w["window_end"]): float(w["zeta2"]) for w in rep.windows()}  # type: ignore[arg-type]
    assert len(zeta2) == 3
    return zeta2

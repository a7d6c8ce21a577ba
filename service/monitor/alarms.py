"""Per-position alarm state machine: ``low_damping``, ``high_damping``, ``sensor_fault``.

Evidence, not single windows. Consecutive 60 s windows overlap (hop 10 s), so three of
them hold 80 s of data, and one window near the upper limit is noisy (the interval widens
with ζ2). The rules:

- ``low_damping`` is raised after ``raise_windows`` consecutive *valid* windows whose point
  estimate is below ``zeta2_low``, provided the latest window's whole interval also lies
  below ``zeta2_low`` (a wide, uninformative interval cannot raise it, and a damper sitting
  on the limit does not either). It is cleared after ``clear_windows`` consecutive valid
  windows above ``zeta2_low + hysteresis``.
- ``high_damping`` mirrors it at ``zeta2_high`` (interval above ``zeta2_high`` to raise;
  point below ``zeta2_high − hysteresis`` to clear). Near the upper bound the interval is
  wide, so this rule is deliberately slower to raise than the low one.
- Invalid windows neither raise nor clear a damping alarm and do not break a streak: they
  carry no information about the damper.
- ``sensor_fault`` is raised after ``sensor_fault_windows`` consecutive windows with faults
  (any status) and cleared after ``clear_windows`` consecutive windows without faults.

The gap between the raise and clear thresholds is the hysteresis; with the streaks it keeps
an estimate wandering around a threshold from flapping. The initial state is injectable
(restored from the store after a restart), so no alarm is raised twice and no clear lost.
A restored kind also carries the time of the event that set it: windows ending at or before
it were judged by the run that stored it (a restart resumes on data from before its last
window), so for that kind they count toward no streak and decide nothing. Without this, a
restart re-reading the worn minutes just before a stored clear would raise the alarm again.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from service.config import AlarmConfig
from service.records import AlarmEvent, AlarmKind, RestoredAlarm, WindowResult

KINDS: tuple[AlarmKind, ...] = ("low_damping", "high_damping", "sensor_fault")


@dataclass
class _Streak:
    """Counts of consecutive windows for raising and clearing one alarm kind."""

    to_raise: int = 0
    to_clear: int = 0


class AlarmMachine:
    """Alarm state of one damper position."""

    def __init__(
        self, position: str, cfg: AlarmConfig, *, active: Mapping[str, bool | RestoredAlarm] | None = None
    ) -> None:
        unknown = set(active or {}) - set(KINDS)
        if unknown:
            raise ValueError(f"unknown alarm kinds in restored state: {sorted(unknown)}")
        self.position = position
        self.cfg = cfg
        restored = {k: v if isinstance(v, RestoredAlarm) else RestoredAlarm(bool(v))
                    for k, v in (active or {}).items()}
        self._active: dict[AlarmKind, bool] = {k: restored.get(k, RestoredAlarm(False)).active for k in KINDS}
        self._since: dict[AlarmKind, float] = {k: restored.get(k, RestoredAlarm(False)).since for k in KINDS}
        self._streak: dict[AlarmKind, _Streak] = {k: _Streak() for k in KINDS}

    @property
    def active(self) -> dict[str, bool]:
        return dict(self._active.items())

    def update(self, w: WindowResult) -> list[AlarmEvent]:
        """Feed one window (in time order); return the transitions it caused."""
        events: list[AlarmEvent] = []
        events += self._sensor(w)
        if w.status != "invalid" and w.zeta2 is not None:
            events += self._damping(w)
        return events

    def _transition(self, kind: AlarmKind, raised: bool, w: WindowResult, reasons: tuple[str, ...]) -> AlarmEvent:
        self._active[kind] = raised
        self._streak[kind] = _Streak()
        return AlarmEvent(
            position=self.position,
            state="raised" if raised else "cleared",
            kind=kind,
            at=w.window_end,
            zeta2=w.zeta2,
            reasons=reasons,
        )

    def _judged(self, kind: AlarmKind, w: WindowResult) -> bool:
        """True if the run that stored this kind's state already judged window ``w``."""
        return w.window_end <= self._since[kind]

    def _sensor(self, w: WindowResult) -> list[AlarmEvent]:
        if self._judged("sensor_fault", w):
            return []
        s = self._streak["sensor_fault"]
        faulty = bool(w.faults)
        s.to_raise = s.to_raise + 1 if faulty else 0
        s.to_clear = 0 if faulty else s.to_clear + 1
        if not self._active["sensor_fault"] and s.to_raise >= self.cfg.sensor_fault_windows:
            return [self._transition("sensor_fault", True, w, w.faults)]
        if self._active["sensor_fault"] and s.to_clear >= self.cfg.clear_windows:
            return [self._transition("sensor_fault", False, w, ())]
        return []

    def _damping(self, w: WindowResult) -> list[AlarmEvent]:
        c = self.cfg
        z = float(w.zeta2)  # type: ignore[arg-type]
        z_hi = w.zeta2_high if w.zeta2_high is not None else z
        z_lo = w.zeta2_low if w.zeta2_low is not None else z
        out: list[AlarmEvent] = []
        checks: tuple[tuple[AlarmKind, bool, bool, bool], ...] = (
            ("low_damping", z < c.zeta2_low, z_hi < c.zeta2_low, z > c.zeta2_low + c.hysteresis),
            ("high_damping", z > c.zeta2_high, z_lo > c.zeta2_high, z < c.zeta2_high - c.hysteresis),
        )
        for kind, beyond, interval_beyond, back_inside in checks:
            if self._judged(kind, w):
                continue
            s = self._streak[kind]
            s.to_raise = s.to_raise + 1 if beyond else 0
            s.to_clear = s.to_clear + 1 if back_inside else 0
            if not self._active[kind]:
                if s.to_raise >= c.raise_windows and interval_beyond:
                    out.append(self._transition(kind, True, w, (f"zeta2 {z:.3f} over {s.to_raise} windows",)))
            elif s.to_clear >= c.clear_windows:
                out.append(self._transition(kind, False, w, ()))
        return out

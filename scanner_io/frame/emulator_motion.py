"""The emulated frame's motion: a 15-block planner queue, trapezoidal moves, feed hold, homing.

A mixin of :class:`scanner_io.frame.emulator.GrblEmulator` (it shares the emulator's lock and state).
A background thread advances the physical position every few milliseconds of wall time, scaled by
``time_scale``: accelerate at the ``$12x`` limit, cruise at the ``$11x`` max rate (or the G1 feed), and brake so
as to stop at the block end; a feed hold brakes to ``Hold:0``. Each block ends at rest (the frame makes
single-axis moves between levels, so GRBL's junction blending would change nothing measurable).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from scanner_io.frame import protocol as P


@dataclass
class _Block:
    target: list[float]        # physical position, mm
    feed_mm_s: float | None    # None: rapid (G0)
    line_no: int
    alarm_fraction: float | None = None
    start: list[float] | None = None


class MotionMixin:
    """Planner, stepping and homing for GrblEmulator."""

    def _home(self) -> str | None:
        """Seek the +Z switch at $25, locate it at $24, pull off by $27; MPos becomes -pulloff."""
        self._wait_queue_empty()
        with self._lock:
            self._homing = True
            self._state = "Home"
        pulloff = float(self.settings[27])
        seek = float(self.settings[25]) / 60.0
        locate = float(self.settings[24]) / 60.0
        z = self._phys[2]
        duration = abs(z) / seek + 2 * pulloff / locate + pulloff / seek
        end = time.monotonic() + duration / self.time_scale
        start_pos = list(self._phys)
        while time.monotonic() < end:
            with self._lock:
                if not self._homing:     # reset or alarm during homing
                    return None
                frac = 1.0 - (end - time.monotonic()) * self.time_scale / duration
                for i in range(3):
                    self._phys[i] = start_pos[i] * (1.0 - min(frac, 1.0))
            time.sleep(0.01)
        with self._lock:
            if not self._homing:
                return None
            self._homing = False
            self._phys = [-pulloff, -pulloff, -pulloff]
            self._offset = [0.0, 0.0, 0.0]
            self._homed = True
            self._state = "Idle"
        return "ok"

    def _wait_queue_empty(self) -> None:
        with self._lock:
            while self._blocks and self._running and self._state != "Alarm":
                self._idle.wait(0.05)

    def _queue_move(self, axes: dict[int, float], n: int) -> str | None:
        m = self._modal
        with self._lock:
            # Plan from the end of the queue: that is where this move starts.
            base = list(self._blocks[-1].target) if self._blocks else list(self._phys)
            mpos_base = [b - o for b, o in zip(base, self._offset)]
            target_mpos = list(mpos_base)
            for i, v in axes.items():
                target_mpos[i] = v if m["absolute"] else mpos_base[i] + v
            if self.settings[20]:
                for i in range(3):
                    travel = float(self.settings[130 + i])
                    if not (-travel - 1e-6 <= target_mpos[i] <= 1e-6):
                        self.inject_alarm(2)   # GRBL: soft limit -> ALARM:2, no ok, reset to continue
                        return None
            target = [t + o for t, o in zip(target_mpos, self._offset)]
            feed = None if m["motion"] == 0 else m["feed"] / 60.0
            while len(self._blocks) >= P.PLANNER_BLOCKS and self._running and self._state != "Alarm":
                self._idle.wait(0.05)          # planner full: ok is held back until there is room
            if self._state == "Alarm":
                return "error:9"
            # an alarm for this line is armed as the block is queued, under the lock: armed after it, the motion
            # thread of a loaded machine could already have run the whole move and the alarm would trip at its end
            armed = self.faults.alarm_at_line == n
            self._blocks.append(_Block(target, feed, n, alarm_fraction=0.5 if armed else None))
            if armed:
                self._alarm_armed_line = n
            if not self._hold:
                self._state = "Run"
        return "ok"

    def _motion(self) -> None:
        last = time.monotonic()
        while self._running:
            time.sleep(self.TICK_S)
            now = time.monotonic()
            dt = (now - last) * self.time_scale
            last = now
            fire = None
            with self._lock:
                if self._blocks:
                    fire = self._step(dt)
                elif self._state == "Run":
                    self._state = "Idle"
                    self._idle.notify_all()
            if fire is not None:
                self.inject_alarm(fire)

    def _step(self, dt: float) -> int | None:
        block = self._blocks[0]
        if block.start is None:
            block.start = list(self._phys)
        delta = [t - p for t, p in zip(block.target, self._phys)]
        remaining = math.sqrt(sum(d * d for d in delta))
        total = math.sqrt(sum((t - s) ** 2 for t, s in zip(block.target, block.start))) or 1.0
        if remaining < 1e-6:
            self._finish_block()
            return None
        unit = [d / remaining for d in delta]
        vmax = min(float(self.settings[110 + i]) / 60.0 / abs(u) for i, u in enumerate(unit) if abs(u) > 1e-12)
        accel = min(float(self.settings[120 + i]) / abs(u) for i, u in enumerate(unit) if abs(u) > 1e-12)
        if block.feed_mm_s is not None:
            vmax = min(vmax, block.feed_mm_s)
        if self._hold:
            v_new = max(self._v - accel * dt, 0.0)
            if v_new == 0.0:
                self._state = "Hold:0"
        else:
            # Accelerate, cruise, and brake so as to stop exactly at the block end.
            v_new = min(self._v + accel * dt, vmax, math.sqrt(2.0 * accel * remaining))
            v_new = max(v_new, min(vmax, 0.2))   # a stepper never crawls slower than its minimum rate
            self._state = "Run"
        step = 0.5 * (self._v + v_new) * dt
        self._v = v_new
        if block.alarm_fraction is not None:
            # An armed alarm trips where the move passes its fraction, within this tick if the tick reaches
            # it: on a loaded machine one (time-scaled) tick can span the whole move, which must not skip it.
            to_alarm = remaining - (1.0 - block.alarm_fraction) * total
            if step >= to_alarm:
                self._phys = [p + u * max(to_alarm, 0.0) for p, u in zip(self._phys, unit)]
                return self.faults.alarm_code
        if step >= remaining:
            self._phys = list(block.target)
            self._finish_block()
        else:
            self._phys = [p + u * step for p, u in zip(self._phys, unit)]
        # Hard limits: the physical travel ends at the switch (0) and at -max travel.
        for i in range(3):
            if self._phys[i] > 0.5 or self._phys[i] < -float(self.settings[130 + i]) - 0.5:
                return 1
        return None

    def _finish_block(self) -> None:
        self._blocks.pop(0)
        self._v = 0.0   # each block ends at rest: single-axis moves between levels, no junction blending
        if not self._blocks:
            self._state = "Hold:0" if self._hold else "Idle"
            self._idle.notify_all()
        else:
            self._idle.notify_all()

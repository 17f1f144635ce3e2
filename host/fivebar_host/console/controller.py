"""The console's hold on the device: one control thread, a job queue, sessions run as steps.

The :class:`Controller` owns the link client (:class:`~fivebar_host.link.client.Device`) in ONE
thread, the control thread.  That thread polls the device continuously (its polls vouch for the
client's heartbeat thread, which sends the Heartbeats that keep the motors on), runs the jobs the
web application submits (connect, zero, start, pause ...) one after the other between polls, and
advances the running session one step per loop.  Nothing else reads the Device; the only other
writers are the heartbeat thread and STOP (EStop, and the Stop of a lost page), which the web
handler writes at once under the client's write lock (``Device.send_nowait``).

A session is a list of blocks (:class:`Block`: a planned trajectory, its repetitions and the rest
before it).  Each block is configured, uploaded, armed and started through the same library calls
as ``fivebar-host run``; the session is recorded in one MCAP log through
:func:`~fivebar_host.link.session.open_recorder`, and summarized with
:func:`~fivebar_host.link.session.tracking_summary`.

Each repetition is one Start: it ends in HOLD at the trajectory's end pose, which is its start
pose, so the next one (the firmware starts a trajectory only from its start, within
``start_tolerance_deg``) never depends on the host's timing.  Pause is a controlled stop at the
end of the current repetition: the device holds there until Resume starts the next one.  Stop is a controlled
stop at once, then the motors off.  The STOP button is the EStop command: the motors off in the
device's next tick and the ESTOP fault latched until Clear fault.
"""

from __future__ import annotations

import concurrent.futures as cf
import queue
import threading
import time
import traceback
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from ..errors import FivebarError, LinkError, UnreachableError
from ..link.client import CommandRefused, Device, fault_names, state_name
from ..link.config import DeviceConfig
from ..link.session import _Sink, open_recorder, tracking_summary
from ..mechanism.kinematics import elbows, forward
from ..protocol import messages as M
from . import CONSOLE_HEARTBEAT_TIMEOUT_MS  # noqa: F401 - the console's default, here too
from .faults import describe_faults

#: Seconds the joints hold still after a controlled stop before the motors go off.
HOLD_BEFORE_DISARM_S = 0.3
#: Seconds between arming and starting (the PID settles on the start pose).
SETTLE_S = 0.1
#: How many state changes the controller remembers (with host times, for tests and benchmarks).
STATE_LOG_LEN = 256
#: Telemetry ticks the live fingertip-force estimate filters over (its smoothing window, odd).
FORCE_WINDOW_TICKS = 101
#: Seconds between two live fingertip-force estimates (the live view repeats the last one between).
FORCE_PERIOD_S = 0.1
#: The homing speed of the console, deg/s (fivebar_host.link.homing's tests' speed: twice the default).
HOMING_SPEED_DEG_S = 10.0
#: Seconds the heartbeat thread keeps sending after the control thread's last poll: a control
#: loop that hangs (a bug, a deadlock) stops the Heartbeats, and the device the motors, this
#: long plus its heartbeat timeout later.  Far above the control loop's own stalls (tens of ms
#: measured under load), far below a person's reaction to a device that does not stop.
CONTROL_LIVENESS_S = 0.5
#: The interpreter's thread switch interval in the console, s (Python's default: 5 ms).  A thread
#: that wakes (the heartbeat thread, the control thread on a frame) waits for the interpreter lock
#: until the running thread has had this long; with the web server, the recording and the control
#: thread all busy, that wait repeats once per busy thread.
SWITCH_INTERVAL_S = 0.001
#: The states in which the motors may be on (a controlled stop means something).
_MOTION_STATES = (M.State.RUNNING, M.State.ARMED, M.State.HOLD, M.State.HOMING)


def tune_interpreter() -> float:
    """Set the process's thread switch interval to :data:`SWITCH_INTERVAL_S` and move every object
    alive now out of the garbage collector's reach (``gc.freeze``); returns the interval (s).

    A full collection stops every thread, the heartbeat thread too, for as long as it takes to
    traverse the heap: 110-134 ms measured for the console's 181,000 objects after its imports
    (2 cores, load average 5), several times that on a loaded machine, and it comes every few
    minutes of a session.  Frozen, the modules, the web server and the plans are never traversed
    again; the collections see only what was made since (a session's telemetry is in numpy
    arrays, few objects)."""
    import gc
    import sys

    sys.setswitchinterval(SWITCH_INTERVAL_S)
    gc.freeze()
    return SWITCH_INTERVAL_S


@dataclass
class Block:
    """One block of a session: a planned trajectory run ``repetitions`` times after ``rest_s``.

    ``fixed`` is the encoded trajectory (:class:`~fivebar_host.planning.fixedpoint.FixedTrajectory`),
    ``traj`` its plan as JSON, ``config`` the device configuration for it."""

    name: str
    fixed: Any
    traj: dict[str, Any]
    config: DeviceConfig
    repetitions: int
    cycle_s: float
    rest_s: float = 0.0
    amplitude: float | None = None


@dataclass
class Run:
    """A session in progress (or just finished): what it runs and how far it got."""

    blocks: list[Block]
    log_path: Path
    meta: dict[str, Any] = field(default_factory=dict)
    block: int = 0
    reps_done: int = 0             # repetitions finished in the current block
    phase: str = "starting"        # starting, rest, running, pausing, paused, stopping, saving, finished
    outcome: str | None = None     # completed, stopped, interrupted, fault, error
    detail: str = ""
    pause_req: bool = False
    resume_req: bool = False
    stop_req: str | None = None    # the reason of a controlled stop
    rep_t0_tick: int | None = None # device tick when the current repetition began
    rest_end_s: float = 0.0
    t_start_ns: int = field(default_factory=time.time_ns)
    t_end_ns: int | None = None
    summary: dict[str, Any] = field(default_factory=dict)
    block_results: list[dict[str, Any]] = field(default_factory=list)
    block_ticks: list[tuple[int, int]] = field(default_factory=list)   # device ticks of each block
    telemetry: Any = field(default=None, repr=False)    # the session's TelemetryLog, once finished

    @property
    def active(self) -> bool:
        return self.outcome is None


class Controller:
    """The device and its sessions, driven from one control thread (see the module doc).

    ``on_change()`` is called (in the control thread) whenever the status changes: connection,
    state, fault, session progress.  Everything public is thread-safe: it either reads an
    immutable snapshot or submits a job to the control thread and returns its Future.
    """

    def __init__(self, *, record_dir: str | Path = "logs", sim_executable: str | None = None,
                 on_change: Callable[[], None] | None = None, loop_poll_s: float = 0.002,
                 heartbeat_thread: bool = True, heartbeat_rt: bool = True) -> None:
        self.record_dir = Path(record_dir)
        self.heartbeat_thread = bool(heartbeat_thread)   # False: the control thread's polls send them
        self.heartbeat_rt = bool(heartbeat_rt)           # the heartbeat thread asks for SCHED_FIFO
        tune_interpreter()
        self.sim_executable = sim_executable
        self.on_change = on_change
        self.loop_poll_s = float(loop_poll_s)
        self.dev: Device | None = None
        self.sim: Any = None
        self.port: str | None = None
        self.config = DeviceConfig()
        self.geometry: Any = None
        self.branch = 1
        self.zeroed = False
        self.homed = False
        self.error = ""
        self.run: Run | None = None
        self.last_run: Run | None = None
        self.fault_bits = 0
        self.fault_joint = 255
        self.fault_value = 0
        self.state_log: deque[tuple[int, str]] = deque(maxlen=STATE_LOG_LEN)  # (host ns, state)
        self.on_session_end: list[Callable[[Run], None]] = []
        self._last_state: int | None = None
        self._telemetry: tuple[M.Telemetry, int] | None = None
        self._frames = 0
        self._sink: _Sink | None = None
        self._rec: Any = None
        self._events: deque[M.Event] = deque()
        self._cycle_events = 0
        self._run_done_events = 0
        self._hist: deque[tuple[int, int, int, int, int, int]] = deque(maxlen=FORCE_WINDOW_TICKS + 8)
        self._blocking = False           # a job that waits on the device itself (homing) runs
        self.estop_sent_ns: deque[int] = deque(maxlen=STATE_LOG_LEN)   # host ns of each STOP frame
        self.force_design: Any = None    # the design the force estimate uses (None: no estimate)
        self._force_cache: tuple[float, list[float] | None] = (-1e9, None)
        self._gen: Iterator[None] | None = None
        self._jobs: deque[tuple[Callable[[], Any], cf.Future]] = deque()
        self._wake = threading.Event()
        self._quit = threading.Event()
        self._status: dict[str, Any] = {}
        self._refresh_status()
        # The recording (a dict and a JSON line per telemetry frame, MCAP chunks) runs in its own
        # thread: the control thread only queues the frames, so its Heartbeats are never late.
        self._rec_q: queue.SimpleQueue = queue.SimpleQueue()
        self._rec_thread = threading.Thread(target=self._record_main, name="fivebar-console-record",
                                            daemon=True)
        self._rec_thread.start()
        self._thread = threading.Thread(target=self._main, name="fivebar-console-control", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ public, thread-safe --
    def submit(self, fn: Callable[[], Any], *, first: bool = False) -> cf.Future:
        """Run ``fn()`` in the control thread; ``first`` puts it ahead of the queued jobs (STOP)."""
        fut: cf.Future = cf.Future()
        if first:
            self._jobs.appendleft((fn, fut))
        else:
            self._jobs.append((fn, fut))
        self._wake.set()
        return fut

    @property
    def status(self) -> dict[str, Any]:
        """The latest status snapshot (a dict that is replaced, never changed in place)."""
        return self._status

    def close(self) -> None:
        """Stop any motion, disconnect, stop the simulator and the control thread."""
        if self._thread.is_alive():
            try:
                self.submit(self._disconnect).result(timeout=10)
            except Exception:  # noqa: BLE001 - closing anyway
                pass
            self._quit.set()
            self._wake.set()
            self._thread.join(timeout=5)
        # the recording thread's last jobs (a session's summary and its listeners) before leaving
        drained = threading.Event()
        self._rec_q.put((lambda _a, _n: drained.set(), None, 0))
        drained.wait(timeout=30)

    # commands (each returns a Future; the result is a short message for the page)
    def connect(self, port: str | None = None, simulator: bool = False) -> cf.Future:
        return self.submit(lambda: self._connect(port, simulator))

    def disconnect(self) -> cf.Future:
        return self.submit(self._disconnect)

    def estop(self) -> cf.Future:
        """The STOP button, from any thread: the EStop frame goes out at once from the calling
        thread (:meth:`Device.send_nowait`, behind no job and no poll of the control thread);
        then, ahead of every queued job, the control thread marks the session and sends EStop
        again reliably (its Ack checked).  During homing only the frame is sent (the homing
        job sees the fault itself)."""
        dev = self.dev
        if dev is not None:
            try:
                dev.send_nowait(M.EStop())
                self.estop_sent_ns.append(time.time_ns())
            except LinkError:
                pass      # the port is gone: the reliable command below reports it
        if self._blocking:
            fut: cf.Future = cf.Future()
            fut.set_result("STOP sent: motors off, ESTOP latched")
            return fut
        return self.submit(self._estop, first=True)

    def clear_fault(self) -> cf.Future:
        return self.submit(self._clear_fault)

    def zero(self) -> cf.Future:
        return self.submit(self._zero)

    def start_session(self, blocks: list[Block], meta: dict[str, Any] | None = None,
                      log_path: str | Path | None = None) -> cf.Future:
        """Open the session's log here, in the calling thread (the Foxglove scene of the plan takes
        longer than a heartbeat timeout, and the motors may be on), then start it in the control
        thread.  Call it off the event loop; the Future ends once the session has started."""
        meta = meta or {}
        if not blocks:
            raise FivebarError("the program has no blocks")
        path = Path(log_path) if log_path else \
            self.record_dir / time.strftime("console-%Y%m%d-%H%M%S.mcap")
        path.parent.mkdir(parents=True, exist_ok=True)
        rec = open_recorder(path, blocks[0].traj)
        for name, data in (meta.get("metadata") or {}).items():
            rec.add_metadata(name, {k: str(v) for k, v in data.items()})

        def job() -> str:
            try:
                return self._start_session(blocks, meta, path, rec)
            except BaseException:
                rec.close({"console": {"outcome": "not started"}})
                raise
        return self.submit(job)

    def pause(self) -> cf.Future:
        return self.submit(self._pause)

    def resume(self) -> cf.Future:
        return self.submit(self._resume)

    def stop(self, reason: str = "stopped") -> cf.Future:
        """Controlled stop of the session now (decelerate, hold, motors off), from any thread:
        the Stop frame goes out at once while the motors may be on, then the control thread
        (ahead of every queued job) marks the session and sends Stop reliably."""
        dev = self.dev
        if dev is not None and dev.state in _MOTION_STATES:
            try:
                dev.send_nowait(M.Stop())
            except LinkError:
                pass
        if self._blocking:
            fut: cf.Future = cf.Future()
            fut.set_result(reason)
            return fut
        return self.submit(lambda: self._controlled_stop(reason), first=True)

    def home(self, design: Any, config: DeviceConfig | None = None,
             speed_deg_s: float = HOMING_SPEED_DEG_S) -> cf.Future:
        """Home both joints against their stops (:func:`fivebar_host.link.homing.home`); the
        device then holds the design's start pose.  STOP and a lost page still act meanwhile."""
        return self.submit(lambda: self._home(design, config or self.config, speed_deg_s))

    def _home(self, design: Any, config: DeviceConfig, speed_deg_s: float) -> str:
        from ..link.homing import HomingParams, home

        dev = self._need_device()
        if self.run is not None and self.run.active:
            raise FivebarError("a session is running: stop it first")
        if self.fault_bits:
            raise FivebarError("a fault is latched: clear it first")
        if dev.state in (M.State.ARMED, M.State.HOLD):
            dev.disarm()
        finger = None
        if self.sim is not None:
            # the simulated finger out of the thimble while homing, as on the device
            reply = self.sim.command("get finger_k_N_per_mm").split()
            finger = reply[-1] if len(reply) == 3 and reply[0] == "value" else None
            self.sim.set("finger_k_N_per_mm", 0)
        self._blocking = True
        try:
            res = home(dev, design, config=config, configure=True, params=HomingParams(speed_deg_s=speed_deg_s))
        finally:
            self._blocking = False
            if finger is not None:
                self.sim.set("finger_k_N_per_mm", finger)
        self.config = config
        self.zeroed = bool(res.zeroed)
        self.homed = True
        return f"homed: both joints at their stops, now holding the start pose (state {res.state})"

    def call(self, fn: Callable[[Device], Any]) -> cf.Future:
        """Run ``fn(device)`` in the control thread (e.g. homing); needs a connected device."""
        def job() -> Any:
            dev = self._need_device()
            if self.run is not None and self.run.active:
                raise FivebarError("a session is running: stop it first")
            return fn(dev)
        return self.submit(job)

    def live(self) -> dict[str, Any] | None:
        """The newest telemetry as the live view shows it (link angles, linkage, progress)."""
        latest = self._telemetry
        if latest is None or self.dev is None:
            return None
        t, host_ns = latest
        cfg = self.config
        sp_deg = cfg.counts_to_deg(np.asarray(t.sp, dtype=float) / 65536.0)
        pos_deg = cfg.counts_to_deg(np.asarray(t.pos, dtype=float))
        out: dict[str, Any] = {
            "tick": int(t.tick), "host_ns": int(host_ns), "state": state_name(t.state),
            "sp_deg": [round(float(v), 3) for v in sp_deg],
            "pos_deg": [round(float(v), 3) for v in pos_deg],
            "current_mA": [int(v) for v in t.current_mA], "pwm": [int(v) for v in t.pwm],
            "frames": self._frames,
        }
        out["linkage_mm"] = self._linkage(pos_deg)
        out["force_N"] = self._force(t, pos_deg)
        out["progress"] = self._progress(int(t.tick))
        return out

    # ------------------------------------------------------------------ the control thread --
    def _main(self) -> None:
        while not self._quit.is_set():
            self._run_jobs()
            dev = self.dev
            if dev is None:
                self._wake.wait(0.05)
                self._wake.clear()
                continue
            try:
                if self._gen is not None:
                    self._step_session()
                dev.poll(self.loop_poll_s)
                self._handle_events()
            except LinkError as exc:
                self._link_lost(exc)
            except Exception as exc:  # noqa: BLE001 - the control thread must survive a bug
                self.error = f"internal error: {exc}"
                traceback.print_exc()
                self._changed()

    def _run_jobs(self) -> None:
        while self._jobs:
            fn, fut = self._jobs.popleft()
            if not fut.set_running_or_notify_cancel():
                continue
            try:
                fut.set_result(fn())
            except BaseException as exc:  # noqa: BLE001 - handed to the page
                fut.set_exception(exc)
            self._handle_events()
            self._changed()

    def _need_device(self) -> Device:
        if self.dev is None:
            raise FivebarError("no device connected: connect first")
        return self.dev

    def _changed(self) -> None:
        self._refresh_status()
        if self.on_change is not None:
            try:
                self.on_change()
            except Exception:  # noqa: BLE001 - a listener never stops the control thread
                traceback.print_exc()

    # -- device callbacks (control thread) --------------------------------------------------
    def _on_telemetry(self, t: M.Telemetry, host_ns: int) -> None:
        self._telemetry = (t, host_ns)
        self._frames += 1
        self._hist.append((t.tick, t.pos[0], t.pos[1], t.current_mA[0], t.current_mA[1], t.state))
        if self._sink is not None:
            self._rec_q.put((self._sink.telemetry, t, host_ns))
        if t.state != self._last_state:
            self._state_changed(t.state, host_ns)

    def _on_event(self, e: M.Event, host_ns: int) -> None:
        if self._sink is not None:
            self._rec_q.put((self._sink.event, e, host_ns))
        if e.kind == M.EventKind.FAULT:
            self.fault_bits, self.fault_joint, self.fault_value = int(e.fault), int(e.joint), int(e.value)
        elif e.kind == M.EventKind.FAULT_CLEARED:
            self.fault_bits, self.fault_joint, self.fault_value = 0, 255, 0
        elif e.kind == M.EventKind.ZEROED:
            self.zeroed = True
        elif e.kind in (M.EventKind.CYCLE_DONE, M.EventKind.RUN_DONE):
            self._cycle_events += 1     # each marks one finished repetition
            if e.kind == M.EventKind.RUN_DONE:
                self._run_done_events += 1
        self._events.append(e)
        if e.state != self._last_state:
            self._state_changed(e.state, host_ns)

    def _on_text(self, t: M.Text, host_ns: int) -> None:
        if self._sink is not None:
            self._rec_q.put((self._sink.text, t, host_ns))

    def _state_changed(self, state: int, host_ns: int) -> None:
        self._last_state = state
        self.state_log.append((host_ns, state_name(state)))
        if state == M.State.FAULT and not self.fault_bits and self._telemetry is not None:
            self.fault_bits = int(self._telemetry[0].fault)
        self._changed()

    def _handle_events(self) -> None:
        run = self.run
        while self._events:
            e = self._events.popleft()
            if run is None or not run.active:
                continue
            if e.kind == M.EventKind.CYCLE_DONE:
                run.rep_t0_tick = int(e.tick)
                self._changed()
            elif e.kind == M.EventKind.RUN_DONE:
                self._changed()

    # -- connection --------------------------------------------------------------------------
    def _connect(self, port: str | None, simulator: bool) -> str:
        if self.dev is not None:
            raise FivebarError(f"already connected to {self.port}: disconnect first")
        if not simulator and not port:
            raise FivebarError("give a serial port, or choose the simulator")
        sim = None
        if simulator:
            from ..link.sim import NativeSim

            sim = NativeSim(lockstep=False, executable=self.sim_executable,
                            build=self.sim_executable is None)
            port = sim.port
        try:
            dev = Device(port, on_telemetry=self._on_telemetry, on_event=self._on_event,
                         on_text=self._on_text)
        except BaseException:
            if sim is not None:
                sim.close()
            raise
        dev.take_heartbeat()     # this thread is the control thread: its polls vouch for
        if self.heartbeat_thread:  # the thread that sends the Heartbeats
            dev.start_heartbeat_thread(CONTROL_LIVENESS_S, realtime_priority=self.heartbeat_rt)
        self.dev, self.sim, self.port = dev, sim, port
        self.error = ""
        st = dev.status()
        self.zeroed = bool(st["zeroed"])
        self.fault_bits = int(st["fault_bits"])
        self._last_state = None
        return f"connected to {'the simulator' if sim else port}"

    def _disconnect(self) -> str:
        if self.run is not None and self.run.active:
            self._controlled_stop("interrupted: the console disconnected")
            self._finish_run_now()
        dev, sim = self.dev, self.sim
        if dev is not None:
            for fn in (dev.stop, dev.disarm):
                try:
                    fn()
                except LinkError:
                    pass
            dev.close()
        if sim is not None:
            sim.close()
        self.dev = self.sim = self.port = None
        self._telemetry = None
        self._last_state = None
        self.zeroed = self.homed = False
        return "disconnected"

    def _link_lost(self, exc: Exception) -> None:
        self.error = f"link lost: {exc}"
        if self.run is not None and self.run.active:
            self.run.outcome, self.run.detail = "error", str(exc)
            self._finish_run_now()
        try:
            if self.dev is not None:
                self.dev.close()
        finally:
            self.dev = None
            self._telemetry = None
        self._changed()

    # -- simple commands -------------------------------------------------------------------
    def _estop(self) -> str:
        dev = self._need_device()
        if self.run is not None and self.run.active:
            self.run.stop_req = "STOP (software) pressed"
        dev.estop()
        return "STOP sent: motors off, ESTOP latched"

    def _clear_fault(self) -> str:
        dev = self._need_device()
        dev.clear_fault()
        self.fault_bits, self.fault_joint, self.fault_value = 0, 255, 0
        st = dev.status()
        self.zeroed = bool(st["zeroed"])
        return "fault cleared"

    def _zero(self) -> str:
        dev = self._need_device()
        if self.run is not None and self.run.active:
            raise FivebarError("a session is running: stop it first")
        dev.zero()
        self.zeroed = True
        return "zeroed: the links' present pose is the reference"

    def _pause(self) -> str:
        run = self._need_run()
        if run.phase not in ("running", "rest", "starting"):
            raise FivebarError(f"cannot pause while {run.phase}")
        run.pause_req, run.resume_req = True, False
        if run.phase == "running":
            run.phase = "pausing"
        return "pausing at the end of this repetition"

    def _resume(self) -> str:
        run = self._need_run()
        if run.phase not in ("paused", "pausing"):
            raise FivebarError(f"cannot resume while {run.phase}")
        run.pause_req = False
        run.resume_req = run.phase == "paused"
        if run.phase == "pausing":
            run.phase = "running"
        return "resuming"

    def _need_run(self) -> Run:
        run = self.run
        if run is None or not run.active:
            raise FivebarError("no session is running")
        return run

    def _controlled_stop(self, reason: str) -> str:
        """Decelerate and hold at once; the session step then switches the motors off."""
        run = self.run
        dev = self.dev
        if run is not None and run.active:
            run.stop_req = run.stop_req or reason
            run.phase = "stopping"
        if dev is not None and dev.state in _MOTION_STATES:
            dev.stop()
        return reason

    # -- sessions ------------------------------------------------------------------------------
    def _start_session(self, blocks: list[Block], meta: dict[str, Any], path: Path, rec: Any) -> str:
        dev = self._need_device()
        if self.run is not None and self.run.active:
            raise FivebarError("a session is already running")
        if self.fault_bits:
            raise FivebarError("a fault is latched: " + ",".join(fault_names(self.fault_bits))
                               + ": clear it first")
        if not self.zeroed:
            raise FivebarError("the device is not zeroed: home or zero it first")
        if dev.info is not None:
            rec.add_metadata("fivebar.device", dev.info.to_dict())
        self.run = Run(blocks=blocks, log_path=path, meta=meta)
        self._rec = rec
        self.config = blocks[0].config
        self._sink = _Sink(self.config, rec, dev.info.tick_hz if dev.info else 1000)
        self._gen = self._session_steps(self.run)
        import gc

        gc.freeze()      # what the session's start made (plans, the log): out of the collections
        return f"session started: {len(blocks)} block(s), log {path}"

    def _step_session(self) -> None:
        assert self._gen is not None
        run = self.run
        try:
            next(self._gen)
        except StopIteration:
            self._finish_run_now()
        except (CommandRefused, FivebarError) as exc:
            if run is not None and run.outcome is None:
                run.outcome = "fault" if self.fault_bits else "error"
                run.detail = str(exc)
            self._safe_off()
            self._finish_run_now()

    def _safe_off(self) -> None:
        dev = self.dev
        if dev is None or self.fault_bits:
            return
        for fn in (dev.stop, dev.disarm):
            try:
                fn()
            except LinkError:
                pass

    def _wait_s(self, dt_s: float) -> Iterator[None]:
        end = time.monotonic() + dt_s
        while time.monotonic() < end:
            yield

    def _session_steps(self, run: Run) -> Iterator[None]:
        """The session as a sequence of steps; each ``yield`` lets the loop poll and run jobs.

        The motors stay on from the first block to the last: the device holds the start pose
        through the rests (with the motors off the links sag out of the start tolerance).  From
        DISARMED the first block configures and arms; from HOLD (after homing, which leaves the
        device holding the start pose) the device keeps its configuration and starts at once."""
        dev = self.dev
        assert dev is not None
        for bi, blk in enumerate(run.blocks):
            run.block, run.reps_done = bi, 0
            if bi > 0 and (blk.rest_s > 0 or run.pause_req):
                run.phase = "rest"
                run.rest_end_s = time.monotonic() + blk.rest_s
                self._changed()
                while time.monotonic() < run.rest_end_s or run.pause_req:
                    if run.stop_req or self._fault_now():
                        break
                    phase = "paused" if run.pause_req else "rest"   # a pause holds the rest on
                    if phase != run.phase:
                        run.phase = phase
                        self._changed()
                    yield
                run.resume_req = False
            if run.stop_req or self._fault_now():
                break
            run.phase = "starting"
            self._changed()
            if bi == 0 and dev.state == M.State.DISARMED:
                self.config = blk.config
                dev.configure(blk.config)
                yield
                dev.upload(blk.fixed)
                yield
                dev.arm()
                yield from self._wait_s(SETTLE_S)
            else:
                dev.upload(blk.fixed)     # in HOLD: the next block's trajectory
                yield
            left = blk.repetitions
            first_tick = int(self._telemetry[0].tick) if self._telemetry else 0
            # One Start per repetition: each ends in HOLD exactly at the trajectory's end pose,
            # which is its start pose (the plan is periodic, at rest there), so the next Start
            # (or Resume after a pause) always begins where the firmware requires, whatever the
            # host's timing.  The motion is the same as one Start of all the repetitions, with a
            # hold of one command's round trip at the start pose between two repetitions.
            while left > 0 and not run.stop_req and not self._fault_now():
                done0 = self._run_done_events
                run.rep_t0_tick = int(self._telemetry[0].tick) if self._telemetry else None
                dev.start(1)
                run.phase = "pausing" if run.pause_req else "running"
                self._changed()
                while True:
                    yield
                    if self._fault_now() or run.stop_req:
                        break
                    if self._run_done_events > done0:
                        left -= 1
                        run.reps_done = blk.repetitions - left
                        break
                if run.stop_req or self._fault_now():
                    break
                if run.pause_req and left > 0:
                    run.phase = "paused"     # holding the start pose (HOLD), motors on
                    self._changed()
                    while not run.resume_req and not run.stop_req and not self._fault_now():
                        yield
                    run.resume_req = False
            last_tick = int(self._telemetry[0].tick) if self._telemetry else first_tick
            run.block_ticks.append((first_tick, last_tick))
            run.block_results.append(self._block_result(bi, blk, run.reps_done))
            if run.stop_req or self._fault_now():
                break
        if self._fault_now():
            return
        if run.stop_req:
            run.phase = "stopping"
            self._changed()
            t_end = time.monotonic() + 2.0
            while dev.state == M.State.RUNNING and time.monotonic() < t_end:
                yield
        yield from self._wait_s(HOLD_BEFORE_DISARM_S)
        if self._fault_now():
            return
        dev.disarm()
        if run.stop_req:
            interrupted = run.stop_req.startswith("interrupted: ")
            run.outcome = "interrupted" if interrupted else "stopped"
            run.detail = run.stop_req[len("interrupted: "):] if interrupted else run.stop_req
            return
        run.outcome = "completed"

    def _fault_now(self) -> bool:
        run = self.run
        if self.dev is not None and self.dev.state == M.State.FAULT:
            if run is not None and run.outcome is None:
                names = ",".join(fault_names(self.fault_bits)) or "unknown"
                run.outcome = "fault"
                run.detail = f"{names}" + (f" ({run.stop_req})" if run.stop_req else "")
            return True
        return False

    def _block_result(self, bi: int, blk: Block, reps: int) -> dict[str, Any]:
        return {"block": bi + 1, "name": blk.name, "repetitions_planned": blk.repetitions,
                "repetitions_done": int(reps), "cycle_s": blk.cycle_s, "amplitude": blk.amplitude}

    def _finish_run_now(self) -> None:
        run = self.run
        self._gen = None
        if run is None:
            return
        if run.outcome is None:
            run.outcome = "error"
        if len(run.block_results) <= run.block < len(run.blocks):   # ended inside this block
            run.block_results.append(self._block_result(run.block, run.blocks[run.block], run.reps_done))
            last = int(self._telemetry[0].tick) if self._telemetry else 0
            run.block_ticks.append((run.block_ticks[-1][1] if run.block_ticks else 0, last))
        # "finished" only once the record is stored (the recording thread's _summarize): a page
        # that shows a finished session must find its row completed
        run.phase = "saving"
        run.t_end_ns = time.time_ns()
        sink, rec = self._sink, self._rec
        self._sink = self._rec = None
        summary: dict[str, Any] = {"outcome": run.outcome, "detail": run.detail,
                                   "duration_s": (run.t_end_ns - run.t_start_ns) / 1e9,
                                   "blocks": run.block_results, "log": str(run.log_path),
                                   "faults": fault_names(self.fault_bits)}
        if self.dev is not None:
            summary["link"] = self.dev.link_counters()
            summary["device"] = self.dev.info.to_dict() if self.dev.info else {}
        self.last_run = run
        # after the session's last queued frame: summarize, close the log, tell the listeners
        self._rec_q.put((self._summarize, (run, sink, rec, summary, self.config), 0))
        self._changed()

    def _record_main(self) -> None:
        while True:
            fn, arg, host_ns = self._rec_q.get()
            try:
                fn(arg, host_ns)
            except Exception:  # noqa: BLE001 - a recording error never stops the recording thread
                traceback.print_exc()

    def _summarize(self, args: tuple[Any, ...], _ns: int) -> None:
        """In the recording thread: the session's tracking summary, the log closed, the listeners."""
        run, sink, rec, summary, config = args
        try:
            self._store_summary(run, sink, rec, summary, config)
        finally:
            run.phase = "finished"
            self._changed()

    def _store_summary(self, run: Any, sink: Any, rec: Any, summary: dict[str, Any], config: Any) -> None:
        if sink is not None:
            log = sink.log
            run.telemetry = log
            idx = log.running()
            summary["ticks_run"] = int(idx.size)
            if idx.size:
                try:
                    summary["tracking"] = tracking_summary(log["sp_q16"][idx], log["pos_counts"][idx],
                                                           config, self.geometry)
                except FivebarError as exc:
                    summary["tracking"] = {"error": str(exc)}
        if rec is not None:
            try:
                rec.close({"console": {"outcome": run.outcome, "detail": run.detail}})
            except Exception as exc:  # noqa: BLE001 - the summary still says what happened
                summary["log_error"] = str(exc)
        run.summary = summary
        for cb in self.on_session_end:
            try:
                cb(run)
            except Exception:  # noqa: BLE001
                traceback.print_exc()

    # -- live view helpers ---------------------------------------------------------------------
    def _linkage(self, pos_deg: np.ndarray) -> list[list[float]] | None:
        g = self.geometry
        if g is None:
            return None
        t1, t2 = np.radians(float(pos_deg[0])), np.radians(float(pos_deg[1]))
        bx, bz, dx, dz = (float(v) for v in elbows(g, t1, t2))
        pts = [[0.0, 0.0], [bx, bz]]
        try:
            cx, cz = forward(g, t1, t2, self.branch)
            pts.append([round(float(cx), 2), round(float(cz), 2)])
        except UnreachableError:
            pts.append(None)  # type: ignore[arg-type]
        pts += [[dx, dz], [float(g.L0_mm), 0.0]]
        return [None if p is None else [round(p[0], 2), round(p[1], 2)] for p in pts]

    def _force(self, t: M.Telemetry, pos_deg: np.ndarray) -> list[float] | None:
        """Fingertip force (x, z) in N over the last FORCE_WINDOW_TICKS of telemetry
        (:func:`fivebar_host.logs.force.fingertip_force_N`: current -> torque, minus gravity and
        inertia, through the Jacobian); None without a design, with the motors off, across a
        telemetry gap, or near a singular pose."""
        if self.force_design is None:
            return None
        now = time.monotonic()
        if now - self._force_cache[0] < FORCE_PERIOD_S:    # ~6 ms of numpy: at 10 Hz, not per frame
            return self._force_cache[1]
        f = self._force_now()
        self._force_cache = (now, f)
        return f

    def _force_now(self) -> list[float] | None:
        from ..logs.force import CURRENT_LAG_TICKS, fingertip_force_N

        h = np.array(list(self._hist)[-(FORCE_WINDOW_TICKS + CURRENT_LAG_TICKS):], dtype=np.int64)
        if h.shape[0] < FORCE_WINDOW_TICKS + CURRENT_LAG_TICKS or np.any(np.diff(h[:, 0]) != 1):
            return None
        if not np.all(np.isin(h[:, 5], (M.State.ARMED, M.State.RUNNING, M.State.HOLD))):
            return None
        lag = CURRENT_LAG_TICKS     # the current describes the winding this many ticks earlier
        th = np.radians(self.config.counts_to_deg(h[:-lag, 1:3].astype(float))).T
        cur = h[lag:, 3:5].astype(float).T / 1000.0
        try:
            f = fingertip_force_N(th, cur, design=self.force_design, motor_sign=tuple(self.config.motor_sign),
                                  smooth_window_ticks=FORCE_WINDOW_TICKS)
        except Exception:  # noqa: BLE001 - the live view shows no force rather than failing
            return None
        mid = th.shape[1] // 2          # the filter's centre: its best estimate
        if not f.valid[mid]:
            return None
        return [round(float(f.force_N[0, mid]), 2), round(float(f.force_N[1, mid]), 2)]

    def _progress(self, tick: int) -> dict[str, Any] | None:
        run = self.run if self.run is not None else None
        if run is None:
            return None
        blocks = run.blocks
        bi = min(run.block, len(blocks) - 1)
        blk = blocks[bi]
        in_rep_s = 0.0
        if run.phase in ("running", "pausing") and run.rep_t0_tick is not None:
            hz = self.dev.info.tick_hz if self.dev is not None and self.dev.info else 1000
            in_rep_s = min(blk.cycle_s, max(0.0, (tick - run.rep_t0_tick) / hz))
        left = (blk.repetitions - run.reps_done) * blk.cycle_s - in_rep_s
        if run.phase == "rest":
            left += max(0.0, run.rest_end_s - time.monotonic())
        for b in blocks[bi + 1:]:
            left += b.rest_s + b.repetitions * b.cycle_s
        if not run.active:
            left = 0.0
        return {"block": bi + 1, "blocks": len(blocks), "repetition": min(run.reps_done + 1, blk.repetitions),
                "repetitions": blk.repetitions, "reps_done": run.reps_done, "phase": run.phase,
                "time_left_s": round(max(0.0, left), 1), "rep_elapsed_s": round(in_rep_s, 2),
                "cycle_s": blk.cycle_s}

    # -- status -------------------------------------------------------------------------------
    def _refresh_status(self) -> None:
        dev = self.dev
        run = self.run
        st: dict[str, Any] = {
            "connected": dev is not None, "port": self.port, "simulator": self.sim is not None,
            "device": dev.info.to_dict() if dev is not None and dev.info else None,
            "host_schema_hash": f"0x{M.SCHEMA_HASH:08X}",
            "state": state_name(self._last_state) if self._last_state is not None else None,
            "zeroed": self.zeroed, "homed": self.homed, "error": self.error,
            "faults": describe_faults(self.fault_bits), "fault_joint": self.fault_joint,
            "fault_value": self.fault_value,
            "heartbeat_timeout_ms": self.config.heartbeat_timeout_ms,
        }
        if run is not None:
            st["session"] = {"phase": run.phase, "outcome": run.outcome, "detail": run.detail,
                             "meta": {k: v for k, v in run.meta.items() if isinstance(v, (str, int, float))},
                             "blocks": [{"name": b.name, "amplitude": b.amplitude, "cycle_s": b.cycle_s,
                                         "repetitions": b.repetitions, "rest_s": b.rest_s} for b in run.blocks],
                             "log": str(run.log_path), "summary": run.summary,
                             "progress": self._progress(self._telemetry[0].tick if self._telemetry else 0)}
        else:
            st["session"] = None
        self._status = st

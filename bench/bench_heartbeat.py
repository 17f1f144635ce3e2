"""The console's Heartbeats under load: the gaps between them, and whether the device faults.

The console's :class:`~fivebar_host.console.controller.Controller` connects to the real-time
native simulator, zeroes and arms it with the given heartbeat timeout (the motors on, the
device's watchdog running), and holds it for ``--seconds`` while the host is made busy:

* ``--load N``: N processes spinning on the CPU (``python3 -c "while 1: pass"``), competing with
  the console and the simulator for the cores;
* ``--hog``: a thread in the console's process doing what the console's other threads do
  (JSON-encoding a large dict and numpy work in a loop), competing for the interpreter lock;
* ``--slow-job S``: every second, a job of S seconds in the control thread (as a slow command or
  a slow listener would take), during which it does not poll.

It reports the intervals between the Heartbeats sent (count, mean, p50, p99, p99.9, max, ms),
the device's state at the end and its faults, the simulator's own resyncs (it fell behind), and the
load average during the run.  ``--mode poll`` sends them from the control thread's polls (the
console before the heartbeat thread) for comparison.

    python3 bench/bench_heartbeat.py [--seconds 60] [--load 3] [--hog] [--slow-job 0.3]
        [--mode thread|poll] [--no-rt] [--switch-ms 1] [--heartbeat-timeout-ms 100] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import _paths  # noqa: F401


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--load", type=int, default=0, help="CPU-spinning processes alongside")
    ap.add_argument("--hog", action="store_true", help="a GIL-holding thread in the console's process")
    ap.add_argument("--slow-job", type=float, default=0.0, help="seconds of a job in the control thread, every second")
    ap.add_argument("--mode", choices=("thread", "poll"), default="thread")
    ap.add_argument("--switch-ms", type=float, default=None,
                    help="sys.setswitchinterval in ms (default: the console's)")
    ap.add_argument("--no-rt", action="store_true", help="the heartbeat thread at the ordinary priority")
    ap.add_argument("--heartbeat-timeout-ms", type=int, default=100)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.seconds <= 0 or args.load < 0 or args.slow_job < 0 or args.heartbeat_timeout_ms < 1:
        print("bench_heartbeat: --seconds > 0, --load >= 0, --slow-job >= 0, --heartbeat-timeout-ms >= 1",
              file=sys.stderr)
        return 2

    import numpy as np

    from fivebar_host.console.controller import Controller
    from fivebar_host.link.config import DeviceConfig
    from fivebar_host.link.session import session_plan
    from fivebar_host.mechanism.design import PAPER_DESIGN
    from fivebar_host.planning.fixedpoint import FixedTrajectory

    tmp = Path(tempfile.mkdtemp(prefix="bench-hb-"))
    ctl = Controller(record_dir=tmp, heartbeat_thread=args.mode == "thread",
                     heartbeat_rt=not args.no_rt)   # tunes the interpreter
    if args.switch_ms is not None:
        sys.setswitchinterval(args.switch_ms / 1e3)
    procs: list[subprocess.Popen] = []
    stop = threading.Event()
    out: dict = {"mode": args.mode, "seconds": args.seconds, "load_procs": args.load, "hog": args.hog,
                 "slow_job_s": args.slow_job, "switch_interval_ms": round(sys.getswitchinterval() * 1e3, 3),
                 "heartbeat_timeout_ms": args.heartbeat_timeout_ms, "cpus": os.cpu_count()}
    try:
        ctl.connect(simulator=True).result(timeout=120)
        dev = ctl.dev
        traj = session_plan(PAPER_DESIGN, cycles=1).to_json()
        cfg = DeviceConfig(heartbeat_timeout_ms=args.heartbeat_timeout_ms).for_plan(traj)

        def arm() -> None:   # motors on, holding the plan's start pose: the watchdog runs
            ctl.config = cfg
            dev.configure(cfg)
            dev.zero()
            dev.upload(FixedTrajectory.from_plan(traj))
            dev.arm()
        ctl.submit(arm).result(timeout=30)
        for _ in range(args.load):
            procs.append(subprocess.Popen([sys.executable, "-c", "while 1: pass"]))
        if args.hog:
            def hog() -> None:
                blob = {"k%d" % i: [i * 0.5] * 20 for i in range(400)}
                a = np.random.default_rng(1).standard_normal((200, 200))
                while not stop.is_set():
                    json.dumps(blob)
                    a @ a
                    sum(range(20000))
            threading.Thread(target=hog, daemon=True).start()
        time.sleep(0.5)
        dev.reset_heartbeat_gaps()
        loads = []
        t_end = time.monotonic() + args.seconds
        while time.monotonic() < t_end and ctl.status.get("state") == "ARMED":
            if args.slow_job:
                ctl.submit(lambda: time.sleep(args.slow_job))
            time.sleep(1.0)
            loads.append(os.getloadavg()[0])
        out["held_s"] = round(args.seconds - max(0.0, t_end - time.monotonic()), 1)
        out["heartbeat_gaps"] = dev.heartbeat_gaps()
        out["heartbeats_withheld"] = dev.stats.heartbeats_withheld
        out["heartbeat_priority"] = dev.heartbeat_priority
        out["state_at_end"] = ctl.status.get("state")
        out["faults"] = [f["name"] for f in ctl.status.get("faults", [])]
        out["load_average_1min"] = {"mean": round(sum(loads) / max(1, len(loads)), 2),
                                    "max": round(max(loads, default=0.0), 2)}
        if ctl.sim is not None:
            try:
                out["sim_stats"] = ctl.sim.command("stats")
            except Exception:  # noqa: BLE001 - the simulator's counters are extra
                pass
    finally:
        stop.set()
        for p in procs:
            p.kill()
            p.wait()
        ctl.close()
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        g = out["heartbeat_gaps"]
        print(f"{args.mode}: {g['count']} heartbeat gaps over {out['held_s']} s: mean {g['mean_ms']} ms, "
              f"p99 {g['p99_ms']} ms, p99.9 {g['p999_ms']} ms, max {g['max_ms']} ms; "
              f"device {out['state_at_end']} {','.join(out['faults'])}; thread {out['heartbeat_priority']}; load average "
              f"{out['load_average_1min']['mean']} mean, {out['load_average_1min']['max']} max "
              f"({args.load} spinning processes{', GIL hog' if args.hog else ''}"
              f"{f', {args.slow_job:g} s jobs' if args.slow_job else ''}, switch interval "
              f"{out['switch_interval_ms']} ms); sim: {out.get('sim_stats', '')[:120]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

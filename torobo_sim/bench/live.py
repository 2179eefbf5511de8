"""Live-streaming benchmark: how much the closed loop slows down when a run is watched.

Side by side in one process, interleaved repeats of the same Task 1 run (one model, default
ER settings, one core), timed per step from the first completed step to the last (setup and
the wait for a client excluded):

- ``off``: no live sink (the log only, as ``torobo-sim run``);
- ``rerun``: ``--live --connect`` to a headless rerun gRPC server (``rerun --serve-grpc``, a
  separate process on 127.0.0.1) that receives the whole stream;
- ``foxglove``: ``--live --foxglove`` with a WebSocket client (a separate process) subscribed
  to every channel, reading every message.

Reports, for each, the median over repeats of the wall time per step and of the run
process's CPU time per step (all its threads: rerun's and foxglove's senders included), and
the slowdown of each against ``off`` (goal <= 10 %). On a machine whose cores are busy with
other work (and with the consumers, which run beside the loop here), wall time also counts
the waits for a core; the CPU time is the work the stream adds to the run itself.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CONFIGS = ("off", "rerun", "foxglove")
GOAL = 0.10


def _timed_run(model, steps, out, live):
    """(wall, process CPU) ms per step over steps 2..N (the progress callback stamps each
    completed step)."""
    from torobo_sim.env.task import default_task
    from torobo_sim.runner.closed_loop import run_episode

    stamps = {}

    def progress(done, total):
        if done in (1, total):
            stamps[done] = (time.perf_counter(), time.process_time())

    run_episode(default_task(), model, policy="adaptive", seed=0, steps=steps, out_path=out, live=live,
                progress=progress)
    (w1, c1), (wn, cn) = stamps[1], stamps[steps]
    return 1e3 * (wn - w1) / (steps - 1), 1e3 * (cn - c1) / (steps - 1)


def _foxglove_client(port):
    return subprocess.Popen([sys.executable, "-m", "torobo_sim.bench.live", "--client", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)


def run(quick: bool = False) -> dict:
    import torch

    from torobo_sim import paths
    from torobo_sim.live.foxglove_sink import FoxgloveSink
    from torobo_sim.live.rerun_sink import RerunSink, free_port, start_rerun_server

    torch.set_num_threads(1)
    steps, repeats = (150, 2) if quick else (600, 5)
    model = paths.MODELS_DIR / "pfsm_seed0.pt"
    rr_port = free_port()
    server = start_rerun_server(["--serve-grpc", "--port", rr_port, "--server-memory-limit", "512MiB"], [rr_port])
    times, cpu = {c: [] for c in CONFIGS}, {c: [] for c in CONFIGS}
    received = []
    load_before = os.getloadavg()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for r in range(repeats):
                for config in CONFIGS:
                    out = Path(tmp) / f"{config}{r}.mcap"
                    client = None
                    if config == "off":
                        live = None
                    elif config == "rerun":
                        live = [RerunSink("connect", address=f"rerun+http://127.0.0.1:{rr_port}/proxy")]
                    else:
                        port = free_port()
                        client = _foxglove_client(port)
                        live = [FoxgloveSink(port=port, wait=30)]
                    wall, used = _timed_run(model, steps, out, live)
                    times[config].append(wall)
                    cpu[config].append(used)
                    if client is not None:
                        received.append(int(client.communicate(timeout=60)[0].strip() or 0))
    finally:
        server.kill()
        server.wait()
    med = {c: statistics.median(v) for c, v in times.items()}
    med_cpu = {c: statistics.median(v) for c, v in cpu.items()}
    out = {"steps": steps, "repeats": repeats, "ms_per_step": times, "median_ms_per_step": med,
           "cpu_ms_per_step": cpu, "median_cpu_ms_per_step": med_cpu,
           "slowdown": {c: med[c] / med["off"] - 1.0 for c in CONFIGS if c != "off"},
           "cpu_slowdown": {c: med_cpu[c] / med_cpu["off"] - 1.0 for c in CONFIGS if c != "off"},
           "foxglove_messages_received": received, "goal_max_slowdown": GOAL,
           "load_average_1min": [load_before[0], os.getloadavg()[0]], "cpus": os.cpu_count()}
    print(f"Task 1, {steps} steps x {repeats} interleaved repeats, model {model.name}, one core; "
          f"ms per step over steps 2..N; load average {load_before[0]:.1f} -> {os.getloadavg()[0]:.1f} "
          f"on {os.cpu_count()} cores")
    print(f"  {'config':<10}{'wall':>8}{'slowdown':>10}{'cpu':>8}{'slowdown':>10}   wall, all runs")
    for c in CONFIGS:
        sw = "" if c == "off" else f"{100 * out['slowdown'][c]:+.1f} %"
        sc = "" if c == "off" else f"{100 * out['cpu_slowdown'][c]:+.1f} %"
        print(f"  {c:<10}{med[c]:>8.2f}{sw:>10}{med_cpu[c]:>8.2f}{sc:>10}   {', '.join(f'{v:.2f}' for v in times[c])}")
    print(f"  medians; goal: slowdown <= {100 * GOAL:.0f} %. The foxglove client received {received} messages "
          "per run (all channels)")
    return out


async def _client(port: int) -> int:
    """Connect (retrying while the run starts), subscribe to every channel, count messages
    until the server closes."""
    import asyncio
    import json

    import websockets

    for _ in range(300):
        try:
            ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"])
            break
        except OSError:
            await asyncio.sleep(0.1)
    else:
        return 0
    n = 0
    try:
        async for msg in ws:
            if isinstance(msg, str):
                m = json.loads(msg)
                if m["op"] == "advertise":
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": c["id"], "channelId": c["id"]} for c in m["channels"]]}))
            else:
                n += 1
    except websockets.ConnectionClosed:
        pass
    return n


if __name__ == "__main__" and sys.argv[1:2] == ["--client"]:
    import asyncio

    print(asyncio.run(_client(int(sys.argv[2]))))

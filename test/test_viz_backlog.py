"""A Foxglove client that subscribes and never reads costs the live view bounded memory.

The server (``FoxgloveSink.serve``) keeps at most ``BACKLOG_MESSAGES`` outgoing messages per
client and drops the oldest. Here a client in another process subscribes to every channel and
then never reads; the test logs far more data than the backlog holds (many times what the
kernel's socket buffers can take as well) and measures the resident memory of its own process,
where the server runs. An unbounded queue would grow by about the data logged.
"""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

from mavts_plant.study.viz_sink import BACKLOG_MESSAGES, FoxgloveSink
from support.processes import wait_for
from support.project import REPO
from test_viz import free_port

MESSAGE_BYTES = 200_000
MESSAGES = 1500  # 300 MB logged: far beyond the backlog (64 x 0.2 MB) and the socket buffers (a few MB)
# Allowed growth: the full backlog twice over (a message may be held by the queue and the socket
# writer at once), plus allocator slack.
GROWTH_BOUND_BYTES = 2 * BACKLOG_MESSAGES * MESSAGE_BYTES + 40_000_000

STALLER = textwrap.dedent("""
    import json, sys, time
    sys.path.insert(0, sys.argv[2])
    from support.foxglove_client import connect_when_up
    with connect_when_up(sys.argv[1], 30, keepalive=False) as ws:
        while True:
            message = json.loads(ws.recv(timeout=30))
            if message.get("op") == "advertise":
                ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                    {"id": i + 1, "channelId": c["id"]} for i, c in enumerate(message["channels"])]}))
                break
        print("subscribed", flush=True)
        time.sleep(120)  # never reads again; the test stops this process
""")


def resident_bytes() -> int:
    """This process's resident set size [bytes] (``/proc/self/statm``, second field, in pages)."""
    pages = int(Path("/proc/self/statm").read_text().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE")


def test_a_client_that_never_reads_costs_bounded_memory(tmp_path: Path) -> None:
    sink = FoxgloveSink()
    port = sink.serve(port=free_port())
    log = tmp_path / "staller.log"
    with open(log, "w", encoding="utf-8") as stream:
        staller = subprocess.Popen([sys.executable, "-c", STALLER, f"ws://127.0.0.1:{port}", str(REPO / "test")],
                                   stdout=stream, stderr=subprocess.STDOUT, start_new_session=True)
    channel = next(iter(sink.plot_channels.values()))
    try:
        wait_for(lambda: "subscribed" in log.read_text() and channel.has_sinks(), 60,
                 "the stalling client to subscribe", staller, log)
        payload = "x" * MESSAGE_BYTES
        for k in range(50):  # warm-up: the server's and the allocator's steady state
            channel.log({"k": k, "pad": payload}, log_time=k)
        time.sleep(0.5)
        before = resident_bytes()
        for k in range(MESSAGES):  # a log() that waited for the client would never return (pytest's timeout)
            channel.log({"k": k, "pad": payload}, log_time=1_000 + k)
        time.sleep(0.5)  # let the server's writer take what it can
        growth = resident_bytes() - before
        assert channel.has_sinks() and staller.poll() is None, "the stalled client left: nothing was tested"
    finally:
        staller.kill()  # SIGKILL: a Ctrl-C'd client would wait out its close handshake on a full socket
        staller.wait(timeout=10)
        sink.close()
    logged = MESSAGES * MESSAGE_BYTES
    assert growth <= GROWTH_BOUND_BYTES, (
        f"resident memory grew {growth / 1e6:.1f} MB while {logged / 1e6:.0f} MB went to a client that never "
        f"reads (bound {GROWTH_BOUND_BYTES / 1e6:.1f} MB)")

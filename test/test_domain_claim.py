"""Two runs on one host never share a ROS domain: ``node_processes.claim_domain_id``.

The claim is an exclusive ``flock`` held by the claiming process; the other claimant here is a real
second process (``python -c``), so the lock is tested across processes as two ``mavts hil`` runs would
meet it. ROS-free; every wait is bounded.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from mavts_bringup import node_processes
from mavts_bringup.node_processes import claim_domain_id
from support.project import source_env

HOLDER_TIMEOUT_S = 30.0
# A second process that claims a domain from the same lock folder, prints it, and holds it until stdin closes.
HOLDER = ("import sys; from pathlib import Path; from mavts_bringup.node_processes import claim_domain_id; "
          "print(claim_domain_id(Path(sys.argv[1]), range(1, 4)), flush=True); sys.stdin.read()")


@pytest.fixture
def no_caller_domain(monkeypatch):
    """No ROS_DOMAIN_ID from the caller, and no domain already held by this test process."""
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    held: dict = {}
    monkeypatch.setattr(node_processes, "_held_domain", held)
    yield
    for _, lock in held.values():
        lock.close()  # releases this test's claim


def _holder(lock_dir: Path) -> tuple[subprocess.Popen, int]:
    env = {k: v for k, v in source_env().items() if k != "ROS_DOMAIN_ID"}
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(lock_dir)], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True, env=env)
    try:
        line = holder.stdout.readline()  # the holder prints at once; communicate() below bounds a hang
        if not line.strip().isdigit():
            holder.communicate(timeout=HOLDER_TIMEOUT_S)
            raise AssertionError(f"the holder printed {line!r} instead of a domain id")
        return holder, int(line)
    except BaseException:
        holder.kill()
        raise


def test_a_domain_held_by_another_process_is_not_given_out(tmp_path, no_caller_domain):
    holder, held = _holder(tmp_path)
    try:
        assert held in range(1, 4)
        mine = claim_domain_id(tmp_path, range(1, 4))
        assert mine in range(1, 4) and mine != held
        assert claim_domain_id(tmp_path, range(1, 4)) == mine, "a second call in one process keeps its domain"
    finally:
        holder.communicate("", timeout=HOLDER_TIMEOUT_S)
    # the holder has exited: its lock is released with it, so a new claimant may take that domain
    again, taken = _holder(tmp_path)
    try:
        assert taken != mine
    finally:
        again.communicate("", timeout=HOLDER_TIMEOUT_S)


def test_every_domain_held_is_an_error_naming_the_range(tmp_path, no_caller_domain):
    holder, held = _holder(tmp_path)
    try:
        with pytest.raises(RuntimeError, match=rf"every ROS_DOMAIN_ID in \[{held}, {held}\] is held"):
            claim_domain_id(tmp_path, range(held, held + 1))
    finally:
        holder.communicate("", timeout=HOLDER_TIMEOUT_S)


def test_the_callers_domain_wins(tmp_path, monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", "42")
    assert claim_domain_id(tmp_path) == 42
    assert not list(tmp_path.iterdir()), "a caller's domain takes no lock"

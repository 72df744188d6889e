"""Each process claims a DDS domain of its own (nodes/domain.py), for as long as it lives."""
import fcntl
import os
import subprocess
import sys

import pytest

from stable_ds_ros.nodes.domain import DOMAINS, isolate

CLAIM = ("import sys; from stable_ds_ros.nodes.domain import claim_domain; "
         "d = claim_domain(sys.argv[1]); assert claim_domain(sys.argv[1]) == d; "
         "print(d, flush=True); sys.stdin.read()")


def _claimers(folder, n):
    procs = [subprocess.Popen([sys.executable, "-c", CLAIM, str(folder)], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(n)]
    return procs, [p.stdout.readline().strip() for p in procs]


def _end(procs):
    for p in procs:
        p.stdin.close()
        p.wait(timeout=30)


def test_concurrent_processes_get_different_domains_and_a_dead_ones_is_free_again(tmp_path):
    procs, domains = _claimers(tmp_path, 4)
    try:
        assert all(d.isdigit() and int(d) in DOMAINS for d in domains), domains
        assert len(set(domains)) == 4, domains
    finally:
        _end(procs)
    # The kernel dropped their locks: all 4 can be claimed again.
    held = []
    try:
        for d in domains:
            fd = os.open(tmp_path / f"{d}.lock", os.O_RDWR)
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            held.append(fd)
    finally:
        for fd in held:
            os.close(fd)


def test_a_process_takes_the_one_domain_left_and_fails_when_none_is(tmp_path):
    held = []
    try:
        for d in DOMAINS[1:]:
            fd = os.open(tmp_path / f"{d}.lock", os.O_CREAT | os.O_RDWR)
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            held.append(fd)
        procs, domains = _claimers(tmp_path, 1)
        _end(procs)
        assert domains == [str(DOMAINS[0])]
        fd = os.open(tmp_path / f"{DOMAINS[0]}.lock", os.O_CREAT | os.O_RDWR)
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        held.append(fd)
        proc = subprocess.run([sys.executable, "-c", CLAIM, str(tmp_path)], input="",
                              capture_output=True, text=True, timeout=60)
        assert proc.returncode != 0 and "no free ROS_DOMAIN_ID" in proc.stderr, proc.stderr
    finally:
        for fd in held:
            os.close(fd)


def test_this_run_is_on_a_claimed_domain_on_this_machine_only():
    assert int(os.environ["ROS_DOMAIN_ID"]) in DOMAINS
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert "ROS_STATIC_PEERS" not in os.environ


def test_isolate_takes_an_explicit_domain_and_drops_static_peers():
    env = isolate({"ROS_STATIC_PEERS": "10.0.0.1"}, domain_id=7)
    assert env == {"ROS_DOMAIN_ID": "7", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}


@pytest.mark.parametrize("bad", [-1, 233, "x", 1.5])
def test_isolate_refuses_a_domain_ros_does_not_allow(bad):
    with pytest.raises(ValueError, match="ROS_DOMAIN_ID must be an integer of 0-232"):
        isolate({}, domain_id=bad)

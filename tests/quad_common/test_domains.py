"""Domain claims (quad_common.domains): one DDS domain per flight graph, held by a lock for the flight's life."""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time

import pytest

from quad_common.domains import DomainBusyError, claim_domain, domain_pool, lock_dir
from quad_common.errors import ConfigError


@pytest.fixture(autouse=True)
def own_lock_dir(tmp_path, monkeypatch):
    """Claims in a folder of this test's: no real flight of the machine is seen, none is disturbed."""
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    yield


POOL = {"NNMPC_DOMAIN_POOL": "30-32"}


def test_flights_without_a_domain_take_the_free_ones_in_order_and_give_them_back() -> None:
    a, b, c = (claim_domain("test", POOL) for _ in range(3))
    assert [a.domain, b.domain, c.domain] == [30, 31, 32]
    assert not (a.user_set or b.user_set or c.user_set)
    with pytest.raises(DomainBusyError, match=r"every domain of the pool 30-32 is in use.*NNMPC_DOMAIN_POOL"):
        claim_domain("test", POOL)
    b.release()
    b.release()  # idempotent
    with claim_domain("test", POOL) as again:
        assert again.domain == 31
    a.release()
    c.release()


def test_the_default_pool_starts_at_ros_default_domain() -> None:
    assert domain_pool({}) == range(0, 102)
    with claim_domain("test", {}) as claim:
        assert claim.domain == 0  # a lone flight stays where `ros2 topic echo` looks by default


def test_the_users_domain_is_taken_as_set_and_refused_while_another_flight_holds_it() -> None:
    env = {"ROS_DOMAIN_ID": "57", **POOL}
    with claim_domain("nnmpc fly -> /tmp/first.mcap", env) as first:
        assert (first.domain, first.user_set) == (57, True)
        with pytest.raises(DomainBusyError, match=r"ROS_DOMAIN_ID=57 is in use by another flight .*first\.mcap"):
            claim_domain("second", env)
    with claim_domain("third", env) as again:  # free once released
        assert again.domain == 57


def test_a_claim_ends_with_its_process_however_it_ends() -> None:
    code = (
        "import tempfile, time, sys; tempfile.tempdir = sys.argv[1]\n"
        "from quad_common.domains import claim_domain\n"
        "c = claim_domain('child', {'NNMPC_DOMAIN_POOL': '30-30'}); print(c.domain, flush=True); time.sleep(60)"
    )
    child = subprocess.Popen([sys.executable, "-c", code, tempfile.gettempdir()], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "30"
        with pytest.raises(DomainBusyError):
            claim_domain("test", {"NNMPC_DOMAIN_POOL": "30-30"})
    finally:
        child.kill()  # SIGKILL: no clean-up ran in the child
        child.wait()
    deadline = time.monotonic() + 5.0
    while True:
        try:
            with claim_domain("test", {"NNMPC_DOMAIN_POOL": "30-30"}) as claim:
                assert claim.domain == 30
            break
        except DomainBusyError:
            assert time.monotonic() < deadline, "the killed process's claim was not dropped"
            time.sleep(0.05)
    assert (lock_dir() / "30.lock").exists()


@pytest.mark.parametrize(
    ("env", "message"),
    [
        ({"ROS_DOMAIN_ID": "abc"}, r"ROS_DOMAIN_ID='abc': need an integer in \[0, 232\]"),
        ({"ROS_DOMAIN_ID": "233"}, "ROS_DOMAIN_ID='233'"),
        ({"NNMPC_DOMAIN_POOL": "9-3"}, "NNMPC_DOMAIN_POOL='9-3': need LOW-HIGH"),
        ({"NNMPC_DOMAIN_POOL": "x"}, "NNMPC_DOMAIN_POOL='x'"),
        ({"NNMPC_DOMAIN_POOL": "0-300"}, "NNMPC_DOMAIN_POOL='0-300'"),
    ],
)
def test_bad_domain_settings_are_refused_by_name(env: dict[str, str], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        claim_domain("test", env)


def test_a_single_domain_pool_is_one_number() -> None:
    assert domain_pool({"NNMPC_DOMAIN_POOL": "12"}) == range(12, 13)

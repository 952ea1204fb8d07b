"""One DDS domain per flight graph on a machine: domain claims held by lock files.

Two graphs on one ``ROS_DOMAIN_ID`` see each other: the recorder records both, and a sim can take the
other controller's command for "its" tick, since both start at t = 0 (DESIGN.md §9). So every flight the
launcher starts first claims a domain here, for as long as it runs:

- if the user set ``ROS_DOMAIN_ID``, that domain, and only if no other flight of this machine holds it
  (:class:`DomainBusyError` names the flight that does);
- otherwise the first free domain of the pool: ``NNMPC_DOMAIN_POOL`` (``LOW-HIGH``, inclusive), by default
  0 to 101, the range ROS 2 documents as safe on Linux. A lone flight therefore stays on domain 0, ROS's
  default, where ``ros2 topic echo`` in another shell finds it; a second one at the same time gets 1.

A claim is an exclusive ``flock`` on ``<tmp>/nnmpc-domains-<uid>/<domain>.lock``: the kernel drops it when
its holder ends, however it ends, so a crashed flight never keeps a domain. The lock file holds the
holder's pid and what it flies, for the error message. rclpy-free.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from quad_common.errors import ConfigError, NnmpcError

__all__ = [
    "DEFAULT_POOL",
    "DOMAIN_POOL_ENV",
    "DomainBusyError",
    "DomainClaim",
    "claim_domain",
    "domain_pool",
    "lock_dir",
]

DOMAIN_POOL_ENV = "NNMPC_DOMAIN_POOL"
DEFAULT_POOL = (0, 101)  # ROS 2's documented safe range on Linux (higher ids reach the ephemeral ports)
MAX_DOMAIN = 232  # the highest id whose DDS ports fit in 16 bits


class DomainBusyError(NnmpcError, RuntimeError):
    """No domain could be claimed: the user's is held by another flight, or the whole pool is."""


@dataclass
class DomainClaim:
    """A held domain. ``user_set``: it is the user's ``ROS_DOMAIN_ID``, not one taken from the pool."""

    domain: int
    user_set: bool
    _file: IO[str] | None = field(default=None, repr=False)

    def release(self) -> None:
        """Drop the claim (idempotent); the lock file stays for the next holder."""
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> DomainClaim:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def lock_dir() -> Path:
    """Where the claims live: one folder per user in the temporary directory."""
    return Path(tempfile.gettempdir()) / f"nnmpc-domains-{os.getuid()}"


def domain_pool(env: Mapping[str, str] = os.environ) -> range:
    """The domains a flight may take when the user set none: ``NNMPC_DOMAIN_POOL`` or :data:`DEFAULT_POOL`."""
    text = env.get(DOMAIN_POOL_ENV, "").strip()
    if not text:
        return range(DEFAULT_POOL[0], DEFAULT_POOL[1] + 1)
    low, sep, high = text.partition("-")
    try:
        lo, hi = int(low), int(high if sep else low)
    except ValueError:
        lo, hi = -1, -1
    if not (0 <= lo <= hi <= MAX_DOMAIN):
        raise ConfigError(f"{DOMAIN_POOL_ENV}={text!r}: need LOW-HIGH with 0 <= LOW <= HIGH <= {MAX_DOMAIN}")
    return range(lo, hi + 1)


def _user_domain(env: Mapping[str, str]) -> int | None:
    text = env.get("ROS_DOMAIN_ID", "").strip()
    if not text:
        return None
    try:
        domain = int(text)
    except ValueError:
        domain = -1
    if not 0 <= domain <= MAX_DOMAIN:
        raise ConfigError(f"ROS_DOMAIN_ID={text!r}: need an integer in [0, {MAX_DOMAIN}]")
    return domain


def _try_lock(domain: int, holder: str) -> IO[str] | None:
    """The open, exclusively locked claim file of ``domain``, or None if another process holds it."""
    folder = lock_dir()
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    f = (folder / f"{domain}.lock").open("a+")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.close()
        return None
    f.seek(0)
    f.truncate()
    f.write(f"{os.getpid()} {holder}\n")
    f.flush()
    return f


def _holder(domain: int) -> str:
    try:
        return (lock_dir() / f"{domain}.lock").read_text().strip() or "unknown"
    except OSError:
        return "unknown"


def claim_domain(holder: str = "", env: Mapping[str, str] = os.environ) -> DomainClaim:
    """Claim the user's ``ROS_DOMAIN_ID`` or the first free domain of the pool; see the module docstring.

    ``holder`` says what the claim is for (the flight's bag), to name it to whoever finds the domain busy.
    """
    user = _user_domain(env)
    if user is not None:
        f = _try_lock(user, holder)
        if f is None:
            raise DomainBusyError(
                f"ROS_DOMAIN_ID={user} is in use by another flight on this machine (pid and bag: {_holder(user)}); "
                "two graphs on one domain mix their messages. Unset ROS_DOMAIN_ID (each flight then takes a "
                "free domain of its own) or give this one another domain"
            )
        return DomainClaim(user, True, f)
    pool = domain_pool(env)
    for domain in pool:
        f = _try_lock(domain, holder)
        if f is not None:
            return DomainClaim(domain, False, f)
    raise DomainBusyError(
        f"every domain of the pool {pool.start}-{pool.stop - 1} is in use by a flight on this machine; "
        f"widen it with {DOMAIN_POOL_ENV}=LOW-HIGH or wait for one to end"
    )

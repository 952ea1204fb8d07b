"""Jobs for the execution-layer tests, importable by bare name in Ray's workers too (the tests put this folder on
their PYTHONPATH): a flaky job, a failing one, one whose worker dies, and one that lists the listening sockets."""

from __future__ import annotations

import os
from pathlib import Path


def square(x: int) -> int:
    return x * x


def fails_once(marker: str, value: int) -> int:
    """Raises on the first call (it leaves ``marker`` behind), returns ``value`` on the next."""
    path = Path(marker)
    if not path.exists():
        path.write_text("attempted")
        raise RuntimeError("first attempt fails")
    return value


def always_fails(value: int) -> int:
    raise ValueError(f"job {value} cannot succeed")


def dies_once(marker: str, value: int) -> int:
    """Kills its own process on the first call (a worker dying mid-task); returns ``value`` on the next."""
    path = Path(marker)
    if not path.exists():
        path.write_text("died")
        os._exit(3)
    return value


def thread_settings() -> dict[str, object]:
    """What a job sees of its threads: the environment and the BLAS pools' sizes."""
    from threadpoolctl import threadpool_info

    return {
        "env": {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")},
        "blas_threads": sorted({int(p["num_threads"]) for p in threadpool_info()}),
    }


def listening_sockets() -> list[tuple[str, str, int]]:
    """Every listening TCP socket and bound UDP socket on this machine: (protocol, address, port)."""
    found = []
    for proto in ("tcp", "tcp6", "udp", "udp6"):
        try:
            lines = Path(f"/proc/net/{proto}").read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            local, state = fields[1], fields[3]
            if proto.startswith("tcp") and state != "0A":  # 0A: LISTEN
                continue
            if proto.startswith("udp") and state != "07":  # 07: unconnected (bound)
                continue
            addr_hex, port_hex = local.split(":")
            found.append((proto, _address(addr_hex), int(port_hex, 16)))
    return sorted(found)


def _address(hex_addr: str) -> str:
    raw = bytes.fromhex(hex_addr)
    if len(raw) == 4:
        return ".".join(str(b) for b in raw[::-1])
    words = [raw[i : i + 4][::-1] for i in range(0, 16, 4)]  # /proc prints each 32-bit word in host order
    import ipaddress

    return str(ipaddress.IPv6Address(b"".join(words)))


def as_metrics(fn_name: str, *args: object) -> dict[str, object]:
    """A trial's result (a dict of figures): one of the jobs above, by name, as the figure ``value``; a float
    figure beside it and a nested one, to check that a trial's result comes back whole."""
    value = globals()[fn_name](*args)
    return {"value": value, "half": value / 2 if isinstance(value, int) else None, "nested": {"args": list(args)}}

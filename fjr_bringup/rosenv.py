"""The ROS environment of every process fjr starts: DDS on loopback, a domain of its own."""

from __future__ import annotations

import fcntl
import os
from pathlib import Path
import tempfile
from typing import IO, MutableMapping

#: Domain IDs fjr allocates from (0-101 are valid on every RMW and leave room for ports).
DOMAIN_RANGE = range(1, 102)
LOCK_DIR = Path(tempfile.gettempdir()) / 'fjr-domains'


class DomainLease:
    """An exclusive ROS_DOMAIN_ID held through a lock file while the lease is open."""

    def __init__(self, domain_id: int, handle: IO[str] | None) -> None:
        self.domain_id = domain_id
        self._handle = handle

    def release(self) -> None:
        """Give the domain back."""
        if self._handle is not None:
            self._handle.close()
            self._handle = None


def lease_domain(preferred: int | None = None) -> DomainLease:
    """Take a ROS_DOMAIN_ID no other fjr process on this machine holds.

    Parameters
    ----------
    preferred : int, optional
        Use exactly this ID (no lock taken); must be in 0-101.
    """
    if preferred is not None:
        if not 0 <= preferred <= 101:
            raise ValueError(f'ROS_DOMAIN_ID must be in 0-101, got {preferred}')
        return DomainLease(preferred, None)
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    start = os.getpid() % len(DOMAIN_RANGE)
    ids = list(DOMAIN_RANGE)
    for did in ids[start:] + ids[:start]:
        handle = open(LOCK_DIR / f'{did}.lock', 'w')  # noqa: SIM115 - held by the lease
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        return DomainLease(did, handle)
    raise RuntimeError('no free ROS_DOMAIN_ID in 1-101 on this machine')


def localhost_env(env: MutableMapping[str, str]) -> MutableMapping[str, str]:
    """Keep DDS discovery of ``env`` on loopback (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``).

    Pass ``os.environ`` to configure the current process (before it starts rclpy).

    Parameters
    ----------
    env : mutable mapping
        Environment to update in place.

    Returns
    -------
    mutable mapping
        ``env``.
    """
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.pop('ROS_LOCALHOST_ONLY', None)
    return env


def ros_env(
    domain_id: int, network: bool = False, base: dict[str, str] | None = None
) -> dict[str, str]:
    """Environment for a child process: the domain, and discovery on localhost only.

    Parameters
    ----------
    domain_id : int
    network : bool
        True lets discovery leave this machine (the user's explicit opt-out).
    base : dict, optional
        Environment to start from (default: ``os.environ``).
    """
    env = dict(os.environ if base is None else base)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    if network:
        env.pop('ROS_AUTOMATIC_DISCOVERY_RANGE', None)
        env.pop('ROS_LOCALHOST_ONLY', None)
    else:
        localhost_env(env)
    env.setdefault('PYTHONUNBUFFERED', '1')
    env.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')
    return env

"""``fjr domain``: a leased ROS_DOMAIN_ID for a graph started by hand (a driver, ``ros2 run``).

``fjr run`` and the test sessions lease a domain of their own (:func:`fjr_bringup.rosenv.
lease_domain`: an exclusive lock file per ID in 1-101); a hand-started graph on the same
machine joins that scheme here, so it never shares a domain with a run or a test.
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import time

from fjr_msgs_py.exit_codes import ExitCode

#: Wall period [s] at which the holding loop looks at its stop flag.
HOLD_POLL_S = 0.2


def cmd_domain(args: argparse.Namespace) -> int:
    """Lease a free ROS_DOMAIN_ID (1-101) no fjr run or test on this machine holds.

    fjr domain -- CMD [ARG ...]
        run CMD with ROS_DOMAIN_ID=<leased> and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST,
        holding the lease until it exits; exit with its exit code. E.g.
        fjr domain -- bash      (a shell whose every ros2 / python process is on the domain)
    fjr domain
        print "export ROS_DOMAIN_ID=<id> ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST" and hold
        the lease until SIGINT or SIGTERM (e.g. fjr domain > dom.env & then . dom.env).
    """
    from fjr_bringup.rosenv import lease_domain, ros_env  # not for every command's parser

    command = list(args.cmd)
    if command and command[0] == '--':
        command = command[1:]
    lease = lease_domain()
    try:
        if command:
            try:
                return subprocess.call(command, env=ros_env(lease.domain_id))
            except FileNotFoundError as exc:
                print(f'fjr domain: {exc}', file=sys.stderr)
                return ExitCode.COMMAND_NOT_FOUND
        stop: list[int] = []
        for s in (signal.SIGINT, signal.SIGTERM):  # before the line: a reader may signal
            signal.signal(s, lambda signum, frame: stop.append(signum))
        print(
            f'export ROS_DOMAIN_ID={lease.domain_id} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST',
            flush=True,
        )
        while not stop:
            time.sleep(HOLD_POLL_S)  # holding a lock: nothing to wait on but a signal
        return 0
    finally:
        lease.release()


def add_domain_parser(sub: argparse._SubParsersAction) -> None:
    """The ``domain`` sub-command."""
    p = sub.add_parser(
        'domain',
        help='a leased ROS_DOMAIN_ID for a hand-started graph',
        description=cmd_domain.__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        'cmd',
        nargs=argparse.REMAINDER,
        metavar='-- CMD',
        help='command to run on the leased domain (default: print it and hold)',
    )
    p.set_defaults(func=cmd_domain)

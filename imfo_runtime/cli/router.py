"""`imfo router`: run zenoh's own router that robot, planner and workbench processes connect to.

Example::

    imfo router                                      # tcp/127.0.0.1:7447, no access control
    imfo router --config docs/zenoh/router-acl.json5 # user/password + access control
    imfo runtime --zenoh-config docs/zenoh/client.json5

The handler only parses and delegates to ``imfo_runtime.runtime.router``; Zenoh is imported
inside it so ``imfo --help`` stays fast.
"""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["register"]

_EPILOG = """\
Processes join the router in client mode (docs/zenoh/client.json5), so all their traffic passes
through it and its access control applies; peers would find each other through the router and
talk directly, past it. Multicast scouting and shared memory stay off whatever the file says.
Layout, ACL and TLS: docs/zenoh-router.md.
"""


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``router`` to ``sub``."""
    router = sub.add_parser(
        "router", help="run a Zenoh router (zenoh's router mode) for runtime and client processes",
        description="Hold a Zenoh router session open until SIGINT/SIGTERM. Loopback by default.",
        epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    router.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                        help="endpoint to listen on (repeatable; default: the config file's, "
                             "else tcp/127.0.0.1:7447)")
    router.add_argument("--allow-remote", action="store_true",
                        help="allow a --listen endpoint other machines can reach (0.0.0.0, [::], "
                             "a LAN address); refused without it")
    router.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                        help="another router to link to (repeatable; default: the file's or none)")
    router.add_argument("--config", type=Path, default=None, metavar="FILE",
                        help="Zenoh JSON5 router config passed through (access control, TLS, "
                             "user/password); its mode must be router or absent")
    router.set_defaults(handler=_run_router)


def _run_router(args: argparse.Namespace) -> int:
    # late import: keeps msgspec, zenoh off this module's import path
    from imfo_runtime.runtime.router import RouterConfig, run_router

    return run_router(RouterConfig(
        listen=tuple(args.listen) if args.listen else None,
        connect=tuple(args.connect) if args.connect else None,
        config_file=args.config, allow_remote=args.allow_remote))

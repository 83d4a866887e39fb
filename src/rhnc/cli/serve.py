"""``rhnc serve CONTROLLER [...]``: the robot in 3-D in the browser, its closed loop running in Python."""

from __future__ import annotations

from rhnc.cli.args import DefaultsHelpFormatter, nonneg_int

HELP = "serve a page showing the robot in 3-D tracking a target you drag, the loop running in Python"


def register(sub) -> None:
    p = sub.add_parser(
        "serve",
        help=HELP,
        formatter_class=DefaultsHelpFormatter,
        description=HELP + ". Each browser tab is a session: its own closed loop (the one rhnc track runs), "
        "stepped at the control period and streamed to the page over a WebSocket. Serves only its page, "
        "its script, the controllers' descriptions and the URDF robots' meshes, and the WebSocket /ws (JSON "
        "messages: README, In the browser); at most 64 sessions at once. Prints the URL and runs until "
        "interrupted (Ctrl-C).",
    )
    p.add_argument(
        "controllers",
        nargs="+",
        metavar="CONTROLLER",
        help="controller files written by rhnc train (or JSON exports of them): tracking tasks, Cartesian or joint "
        "space, any arm; several are selectable in the page, each named by its file name without .npz",
    )
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to listen on; anything but loopback (127.0.0.1, ::1, localhost) prints a warning: anyone "
        "who can reach that address can open the page and drive the simulation",
    )
    p.add_argument(
        "--port", type=nonneg_int, default=8765, help="TCP port, 0-65535 (0: a free one, printed with the URL)"
    )
    p.add_argument("--open", action="store_true", help="also open the page in this machine's default web browser")
    p.set_defaults(func=run)


def _loopback(host: str) -> bool:
    import ipaddress

    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name: it may resolve to anything


def run(args) -> int:
    import sys

    from rhnc.errors import InputError
    from rhnc.web.server import serve
    from rhnc.web.session import load_served

    if args.port > 65535:
        raise InputError(f"--port must be in 0..65535, got {args.port}")
    try:
        import aiohttp  # noqa: F401
    except ImportError:
        raise InputError("rhnc serve needs aiohttp: pip install 'rhnc[web]'") from None
    served = load_served(args.controllers)
    if not _loopback(args.host):
        print(
            f"rhnc: warning: listening on {args.host}, not loopback: anyone who can reach this machine on that "
            "network can open the page and drive the simulation",
            file=sys.stderr,
            flush=True,
        )

    def ready(url: str) -> None:
        print(f"serving {', '.join(s.name for s in served)} at {url}  (Ctrl-C to stop)", flush=True)
        if args.open:
            import webbrowser

            webbrowser.open(url)

    try:
        serve(served, args.host, args.port, ready)
    except KeyboardInterrupt:
        print("stopped")
    return 0

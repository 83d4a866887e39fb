"""``rhnc serve CONTROLLER [...]``: the page where the user's mouse is the target, served locally."""

from __future__ import annotations

from rhnc.cli.args import DefaultsHelpFormatter, nonneg_int

HELP = "serve a page where the arm follows your mouse, the controller running in the browser"


def register(sub) -> None:
    p = sub.add_parser(
        "serve",
        help=HELP,
        formatter_class=DefaultsHelpFormatter,
        description=HELP + ". Serves only its page, its scripts and the controllers given; "
        "prints the URL and runs until interrupted (Ctrl-C).",
    )
    p.add_argument(
        "controllers",
        nargs="+",
        metavar="CONTROLLER",
        help="controller files written by rhnc train (or JSON exports), tracking tasks",
    )
    p.add_argument("--host", default="127.0.0.1", help="address to listen on")
    p.add_argument("--port", type=nonneg_int, default=8765, help="port (0: a free one)")
    p.add_argument("--open", action="store_true", help="open the page in the default web browser")
    p.set_defaults(func=run)


def run(args) -> int:
    from rhnc.errors import InputError
    from rhnc.web.server import load_served, make_server, routes

    if args.port > 65535:
        raise InputError(f"--port must be in 0..65535, got {args.port}")
    served = load_served(args.controllers)
    server = make_server(routes(served), args.host, args.port)
    print(f"serving {', '.join(name for name, _ in served)} at {server.url}  (Ctrl-C to stop)", flush=True)
    if args.open:
        import webbrowser

        webbrowser.open(server.url)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        print("stopped")
    finally:
        server.server_close()
    return 0

"""``rhnc robots``: the robots of ``example-robot-data`` with their candidate chains, for a task's ``[arm]``."""

from __future__ import annotations

from rhnc.cli.args import DefaultsHelpFormatter, positive_int

HELP = "list the example-robot-data robots: base link, candidate tip links and their joint counts"


def register(sub) -> None:
    p = sub.add_parser(
        "robots",
        help=HELP,
        description=HELP + '. A chain of [arm] is urdf = "example-robot-data:<robot>" with base_link and '
        "tip_link among these (the tips are the end links; the count is the moving joints from the base; "
        "a tip inside the tree, such as a hand carrying fingers, works too).",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("--min-joints", type=positive_int, default=2, metavar="N", help="list tips of N or more joints")
    p.set_defaults(func=run)


def run(args) -> int:
    from rhnc.arms.urdf_source import robot_chains, robot_names

    robots = robot_names()
    width = max(len(name) for name in robots)
    for name, path in robots.items():
        info = robot_chains(name, path, args.min_joints)
        if info.error is not None:
            print(f"{name:<{width}}  unparsable: {info.error}")
            continue
        tips = ", ".join(f"{tip} ({count} joints)" for tip, count in info.tips.items()) or "none"
        print(f"{name:<{width}}  base {info.base}; tips {tips}")
    return 0

"""``katimage plugins``: list registered plugins of every kind and their parameters."""

from __future__ import annotations


def add_parser(sub) -> None:
    p = sub.add_parser("plugins", help="list the registered plugins (stages, estimators, RICM methods, effects)")
    p.add_argument("kind", nargs="?", help="only this kind (stage, estimator, edge_method, effect)")
    p.add_argument("-v", "--verbose", action="store_true", help="show each plugin's parameters")
    p.set_defaults(func=run)


def run(args) -> int:
    from katimage.registry import KINDS, available

    kinds = [args.kind] if args.kind else list(KINDS)
    for kind in kinds:
        plugins = available(kind)
        print(f"[{kind}]")
        for name, cls in plugins.items():
            print(f"  {name:<20} {cls.summary()}")
            if args.verbose:
                for s in cls.param_specs():
                    rng = "" if s.min is None and s.max is None else f" [{s.min}, {s.max}]"
                    ch = f" one of {list(s.choices)}" if s.choices else ""
                    d = "required" if s.required else f"= {s.default!r}"
                    print(f"      {s.name} {d}{rng}{ch}  {s.help}")
    return 0

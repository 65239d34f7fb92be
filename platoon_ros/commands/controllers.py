"""``platoon controllers``: every registered controller, its parameters, ranges and inputs."""

from __future__ import annotations

import json


def add_parser(sub) -> None:
    p = sub.add_parser(
        "controllers",
        help="list the registered controllers (built-in and plugins)",
        description="List every registered controller (model.type) with its parameters, "
        "defaults, ranges and the broadcasts it reads.",
    )
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=main)


def main(args) -> int:
    from platoon_ros.model import controllers

    described = [cls.describe() for cls in controllers.registry().values()]
    if args.json:
        print(json.dumps(described, indent=1, allow_nan=False))
        return 0
    for c in described:
        print(f"{c['name']}: {c['summary']}")
        if c["source"]:
            print(f"  source: {c['source']}")
        print("  reads: " + (", ".join(f"{i['source']} ({', '.join(i['fields'])})" for i in c["inputs"]) or "nothing"))
        for prm in c["params"]:
            lo = "-inf" if prm["low"] is None else f"{prm['low']:g}"
            hi = "inf" if prm["high"] is None else f"{prm['high']:g}"
            bracket = "(" if prm["low_open"] else "["
            unit = f" {prm['unit']}" if prm["unit"] else ""
            print(f"  {prm['name']} = {prm['default']:g}{unit}  in {bracket}{lo}, {hi}]  {prm['doc']}")
    return 0

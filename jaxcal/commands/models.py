"""`jaxcal models [--json]`: every registered camera model with its parameter names in order."""

from __future__ import annotations

import json


def register(sub) -> None:
    p = sub.add_parser("models", help="list camera models and their parameter names",
                       description="Every registered camera model with its parameters in order (the "
                                   "order --params, calibration.json and COLMAP use).")
    p.add_argument("--json", action="store_true", help='print [{"name": ..., "params": [...]}, ...]')
    p.set_defaults(func=run)


def run(args) -> int:
    from ..camera import list_models

    models = list_models()
    if args.json:
        print(json.dumps([{"name": m.name, "params": list(m.param_names)} for m in models]))
    else:
        for m in models:
            print(f"{m.name:28s} {' '.join(m.param_names)}")
    return 0

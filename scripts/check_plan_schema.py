#!/usr/bin/env python3
"""Validates plan files against docs/plan-format.schema.json with an independent implementation
(the `jsonschema` package from PyPI): python3 scripts/check_plan_schema.py plan.json ..."""
import json
import pathlib
import sys

import jsonschema

schema_path = pathlib.Path(__file__).resolve().parent.parent / "docs" / "plan-format.schema.json"
schema = json.loads(schema_path.read_text())
jsonschema.Draft202012Validator.check_schema(schema)
validator = jsonschema.Draft202012Validator(schema)
failed = 0
for name in sys.argv[1:]:
    errors = list(validator.iter_errors(json.loads(pathlib.Path(name).read_text())))
    for e in errors[:5]:
        print(f"{name}: {'/'.join(map(str, e.path))}: {e.message[:200]}")
    print(f"{name}: {'ok' if not errors else f'{len(errors)} errors'}")
    failed += bool(errors)
sys.exit(1 if failed else 0)

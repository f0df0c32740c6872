"""`make validate`: the long scientific runs. Runs every `research/validate_*.py` module's
`main()`; each writes its measured figures into docs/."""

from __future__ import annotations

import importlib
import pkgutil
import sys
import time

import research


def main() -> int:
    names = sorted(
        m.name for m in pkgutil.iter_modules(research.__path__) if m.name.startswith("validate_")
    )
    if not names:
        print("no validate_* modules found", file=sys.stderr)
        return 1
    failures = []
    for name in names:
        print(f"== research.{name}", flush=True)
        start = time.perf_counter()
        status = importlib.import_module(f"research.{name}").main()
        print(f"   {name}: exit {status or 0} in {time.perf_counter() - start:.0f} s", flush=True)
        if status:
            failures.append(name)
    if failures:
        print(f"failed: {', '.join(failures)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

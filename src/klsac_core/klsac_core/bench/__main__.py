"""``python -m klsac_core.bench`` (see :mod:`klsac_core.bench.cli`)."""

from __future__ import annotations

if __name__ == "__main__":
    import sys

    from klsac_core.bench.cli import main

    sys.exit(main())

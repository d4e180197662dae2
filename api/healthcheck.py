"""``python -m api.healthcheck``: exit 0 if the local service answers ``GET /healthz``, else 1.

The Docker HEALTHCHECK (the slim image has no curl). Port from ``GAITPLAN_PORT``
(default 8000); it asks 127.0.0.1 whatever ``GAITPLAN_HOST`` is.
"""

from __future__ import annotations

import os
import sys
import urllib.request


def main() -> int:
    port = os.environ.get("GAITPLAN_PORT", "8000").strip() or "8000"
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/healthz", timeout=5) as r:  # noqa: S310
            return 0 if r.status == 200 else 1
    except OSError as exc:
        print(f"gaitplan healthcheck: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())

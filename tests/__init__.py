"""relnet's test suite (layout: docs/architecture.md#tests)."""

import os

EVERY_CORE = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
"""The cores the suite was started on, read before conftest pins each pytest-xdist process
to one of them: a test whose process pool is meant to spread over them hands them back
(``os.sched_setaffinity(0, EVERY_CORE)`` as the pool's initializer)."""

"""Print the PostgreSQL URL for the tests if a server answers on 127.0.0.1:5432, else nothing."""

import socket
import sys

URL = "postgresql+psycopg://postgres@127.0.0.1:5432/test"

try:
    with socket.create_connection(("127.0.0.1", 5432), timeout=1.0):
        pass
except OSError:
    sys.exit(0)
try:
    import psycopg

    with psycopg.connect("postgresql://postgres@127.0.0.1:5432/test", connect_timeout=3):
        pass
except Exception as exc:  # noqa: BLE001 - any failure means "not usable"
    print(f"PostgreSQL answers but cannot be used: {exc}", file=sys.stderr)
    sys.exit(0)
print(URL)

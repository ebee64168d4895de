"""Database layer: tables, connections, migrations."""

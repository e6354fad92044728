"""Stored data: the SQLite trial store, its typed records, test-set files."""

"""Test doubles and hooks of the tests (never imported by workbench/, scripts/ or benchmarks/; what
those share with the tests lives in the package and is imported here)."""

"""Test doubles and hooks shared by the tests and the app benchmark (never imported by workbench/)."""

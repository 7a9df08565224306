"""Shared test configuration: this folder is on ``sys.path`` (pytest's rootdir conftest), so test
modules in every sub-folder import the helpers beside it (``from cli_helpers import ...``)."""

"""Moved to tests/support/chain.py (#21 item 8; it was bench/chain.py); ``from chain import
chain_system`` stays importable for one release."""
from support.chain import chain_system  # noqa: F401

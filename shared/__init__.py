"""Shared library: key table, messages, codec, bus helpers, service runner."""

"""Tests of the reach package (mirroring its modules)."""

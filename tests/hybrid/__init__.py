"""Tests of the hybrid package (mirroring its modules)."""

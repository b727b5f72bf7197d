"""Tests that kill the mutants mutmut left alive (see ARCHITECTURE.md, mutation testing)."""

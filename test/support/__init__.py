"""Helpers of the test suite (no tests): probes, node processes, arms, bags, reaching."""

"""Core-level simulation of mapped networks (integer, tick-based) and the estimates drawn from it."""

"""Operator modes: each turns (intent, telemetry, track state) into a VelocityCommand."""

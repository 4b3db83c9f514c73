"""Closed-loop analysis: time-domain metrics, frequency responses, µ bounds and margins."""

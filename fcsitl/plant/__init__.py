"""The plant simulator: helicopter rate dynamics behind the PX4 simulator API (lockstep UDP).

* :mod:`.model` - the pure plant (rate dynamics, servo, limits, delay, attitude quaternion).
* :mod:`.core` - one flight as a pure cycle machine (packets out, controls in, records).
* :mod:`.mavfast` - fast MAVLink 2 framing for the hot path.
* :mod:`.sim` - the thin UDP shell (lockstep / real time, time-outs, re-sends, .tlog).
* :mod:`.app` - the command line (``python -m fcsitl.plant``, ``fcsitl plant``).
"""

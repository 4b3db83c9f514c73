"""The design methods: one list, importable without the design stack (the CLI's choices)."""

from __future__ import annotations

#: the thesis's synthesis methods, in its order (what ``fcsitl reproduce`` reproduces)
THESIS_METHODS: tuple[str, ...] = ("hinf", "lsdp", "di", "mu")

#: every design method (the one list; ``fcsitl design --method`` takes these): the thesis's and
#: the PID baselines real autopilots fly (``--style``, :data:`PID_STYLES`)
METHODS: tuple[str, ...] = (*THESIS_METHODS, "pid")

#: the PID baselines' styles: the autopilot whose rate law the file runs (fcsitl.design.pid)
PID_STYLES: tuple[str, ...] = ("px4", "ardupilot")

#: the methods whose designs are shipped and flown by default (µ-synthesis takes minutes)
SHIPPED_METHODS: tuple[str, ...] = tuple(m for m in THESIS_METHODS if m != "mu")

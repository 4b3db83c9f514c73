"""firmware_model: a fixed-rate discrete-time autopilot rate/attitude loop.

It knows the world only through coefficient files (:mod:`firmware_model.coeffs`) and its
MAVLink/CAN links (:mod:`firmware_model.link`). It never imports :mod:`fcsitl`.

Pure parts: :mod:`.control` (state-space step, control chain, setpoints), :mod:`.params`,
:mod:`.health`, :mod:`.stats`, :mod:`.link.contract`, :mod:`.link.mavio`. The process shell is
:mod:`.runtime` and ``python -m firmware_model`` (:mod:`.__main__`); see docs/firmware.md.
"""

__version__ = "0.1.0"

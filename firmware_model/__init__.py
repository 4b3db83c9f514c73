"""firmware_model: a fixed-rate discrete-time autopilot rate/attitude loop.

It knows the world only through coefficient files (:mod:`firmware_model.coeffs`) and its
MAVLink/CAN links (:mod:`firmware_model.link`). It never imports :mod:`fcsitl`.
"""

__version__ = "0.1.0"

"""The firmware's links: the MAVLink contract (:mod:`.contract`) and the transports."""

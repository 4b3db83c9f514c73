"""Pure control math of the firmware: no sockets, no files, no globals."""

"""``fcsitl keygen``: create a MAVLink 2 signing key for the firmware, the plant and ``fcsitl sitl``."""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import secrets
import sys

from ._common import EXIT_USAGE, INTERRUPTED_MEANING

DESCRIPTION = """\
Create a MAVLink 2 signing key: FILE holds the 32-byte key (mode 0600) and FILE.passphrase the
passphrase it was derived from (mode 0600; key = SHA-256 of the passphrase, the ground
stations' rule), for MAVProxy's 'signing key PASSPHRASE'. Give the same FILE to
'python -m firmware_model --signing-key', 'fcsitl plant --signing-key' and
'fcsitl sitl --signing-key' (docs/security.md). Nothing secret is printed."""

EPILOG = """\
examples:
  fcsitl keygen fw.key
  fcsitl sitl --signing-key fw.key
  printf '%s' 'my passphrase' | fcsitl keygen fw.key --passphrase-stdin --force
  mavproxy.py --master udpout:127.0.0.1:14550 --cmd "signing key $(cat fw.key.passphrase)"
"""

PASSPHRASE_SUFFIX = ".passphrase"


#: this command's exit codes (the end of its --help)
EXIT_CODES = {
    0: "the key file and its passphrase file written (mode 0600)",
    EXIT_USAGE: "a user mistake (the file exists without --force, a bad path), one line on stderr",
    130: INTERRUPTED_MEANING,
}


#: one line for ``fcsitl --help``
SUMMARY = "create a MAVLink 2 signing key file (0600) for --signing-key"


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "keygen",
        help=SUMMARY,
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("file", metavar="FILE", help="key file to create (the passphrase goes to FILE.passphrase)")
    p.add_argument("--force", action="store_true", help="replace FILE (and FILE.passphrase) if they exist")
    p.add_argument(
        "--passphrase-stdin",
        action="store_true",
        help="derive the key from a passphrase read from stdin (one line) instead of a random one",
    )
    p.add_argument("--json", action="store_true", help="print the file names and the key's fingerprint as JSON")
    p.set_defaults(func=run)


def _write_private(path: str, data: bytes, force: bool) -> None:
    """Write ``data`` to ``path`` readable by the owner only (0600), atomically when replacing."""
    if not force:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        try:
            os.write(fd, data)
        finally:
            os.close(fd)
        return
    tmp = f"{path}.tmp{os.getpid()}"
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        os.write(fd, data)
    finally:
        os.close(fd)
    os.replace(tmp, path)


def run(args) -> int:
    from firmware_model.link.signing import KEY_LEN, key_from_passphrase

    path = args.file
    pass_path = path + PASSPHRASE_SUFFIX
    if args.passphrase_stdin:
        passphrase = sys.stdin.readline().rstrip("\r\n")
        if not passphrase:
            print("fcsitl keygen: error: --passphrase-stdin read an empty passphrase", file=sys.stderr)
            return 2
    else:
        passphrase = secrets.token_urlsafe(32)  # 256 bits of randomness, printable for a GCS prompt
    key = key_from_passphrase(passphrase)
    assert len(key) == KEY_LEN
    for p in (path, pass_path):
        if not args.force and os.path.lexists(p):
            print(f"fcsitl keygen: error: {p} exists; use --force to replace it", file=sys.stderr)
            return 2
    try:
        _write_private(path, key, args.force)
        _write_private(pass_path, (passphrase + "\n").encode("utf-8"), args.force)
    except OSError as e:
        print(f"fcsitl keygen: error: cannot write {e.filename or path}: {e.strerror or e}", file=sys.stderr)
        return 2
    fingerprint = hashlib.sha256(key).hexdigest()[:16]  # identifies the key without revealing it
    if args.json:
        print(json.dumps({"key_file": path, "passphrase_file": pass_path, "fingerprint": fingerprint}, indent=1))
    else:
        print(f"wrote {path} (32-byte MAVLink 2 signing key, mode 0600, fingerprint {fingerprint})")
        print(f"wrote {pass_path} (its passphrase, mode 0600: MAVProxy 'signing key PASSPHRASE')")
    return 0

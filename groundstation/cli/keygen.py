"""Write a new MAVLink 2 signing key (32 random bytes, mode 0600) for link.signing_key_file.

    groundstation keygen ~/.config/groundstation/signing.key
    groundstation fly -o link.signing_key_file=~/.config/groundstation/signing.key \\
        -o link.signing_setup=true ...      # once, over USB: gives the vehicle the key

The key itself is never printed; only the file's path is.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from drivers.mavlink.signing import write_key
from groundstation.cli.exits import ExitCode


def register(p: argparse.ArgumentParser) -> None:
    p.description = __doc__
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.add_argument("path", help="key file to create (refused if it exists, unless --force)")
    p.add_argument("--force", action="store_true", help="replace an existing key file")


def run(args: argparse.Namespace) -> int:
    path = Path(args.path).expanduser()
    try:
        write_key(path, overwrite=bool(args.force))
    except FileExistsError:
        print(f"keygen: {path} exists (use --force to replace it; the vehicle then needs the new "
              "key: link.signing_setup = true)", file=sys.stderr)
        return ExitCode.USAGE
    except OSError as exc:
        print(f"keygen: cannot write {path}: {exc.strerror or exc}", file=sys.stderr)
        return ExitCode.USAGE
    print(f"wrote a 32-byte MAVLink signing key to {path} (mode 0600); set "
          f"link.signing_key_file = \"{path}\"")
    return ExitCode.OK

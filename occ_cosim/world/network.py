"""Building the shipped networks: netconvert on each site's plain-XML sources (``sumo_net/NAME.nod.xml``,
``NAME.edg.xml``, ``NAME.con.xml`` -> ``NAME.net.xml``), the check that a committed network equals a rebuild, and
where SUMO's binaries are. Which network a run uses is the site's business (``occ_cosim.world.site``)."""

from __future__ import annotations

import os
import re
import subprocess
import tempfile
from pathlib import Path

import sumo_net

SUMO_NET_DIR = Path(sumo_net.__file__).resolve().parent  # package data: found in a checkout and in a wheel
VTYPES_FILE = SUMO_NET_DIR / "vtypes.add.xml"  # the actors' vehicle and person types, the same on every site
SOURCE_SUFFIXES = (".nod.xml", ".edg.xml", ".con.xml")

# netconvert options (docs/scenarios.md): keep the study's absolute coordinates, an explicit 3 m prioritised crossing
# from the connections file, no U-turns, and opposite-lane links so SUMO cars can pass the parked vehicle.
NETCONVERT_OPTIONS = (
    "--offset.disable-normalization", "true",
    "--no-turnarounds", "true",
    "--opposites.guess", "true",
    "--output.street-names", "false",
)

# The header netconvert writes (time stamp, absolute paths) differs between builds of the same network.
_HEADER_RE = re.compile(r"<!-- generated on .*?-->\s*", re.DOTALL)


def sumo_binary(name: str) -> str:
    """Path of a SUMO binary shipped by the eclipse-sumo wheel (falls back to PATH / SUMO_HOME via sumolib)."""
    try:
        import sumo  # the eclipse-sumo wheel

        candidate = Path(sumo.SUMO_HOME) / "bin" / name
        if candidate.exists():
            return str(candidate)
    except ImportError:
        pass
    import sumolib

    return sumolib.checkBinary(name)


def built_networks() -> list[str]:
    """The shipped networks that have plain-XML sources (each ``NAME.nod.xml`` with its edges and connections)."""
    return sorted(p.name[: -len(".nod.xml")] for p in SUMO_NET_DIR.glob("*.nod.xml"))


def net_file(name: str) -> Path:
    return SUMO_NET_DIR / f"{name}.net.xml"


def build(name: str, out_file: Path | None = None, sources_dir: Path = SUMO_NET_DIR) -> Path:
    """Run netconvert on network ``name``'s plain-XML sources in ``sources_dir`` and write the network to
    ``out_file`` (default: beside them, ``NAME.net.xml``)."""
    out_file = Path(out_file) if out_file is not None else Path(sources_dir) / f"{name}.net.xml"
    nod, edg, con = (f"{name}{suffix}" for suffix in SOURCE_SUFFIXES)
    cmd = [sumo_binary("netconvert"), "--node-files", nod, "--edge-files", edg]
    if (Path(sources_dir) / con).exists():
        cmd += ["--connection-files", con]
    cmd += [*NETCONVERT_OPTIONS, "--output-file", str(out_file.resolve())]
    proc = subprocess.run(cmd, cwd=sources_dir, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"netconvert failed ({proc.returncode}): {proc.stderr.strip()}")
    return out_file


def comparable_text(net_file: Path) -> str:
    """The network file without netconvert's build header."""
    return _HEADER_RE.sub("", Path(net_file).read_text(), count=1)


def committed_matches_rebuild(name: str, committed: Path | None = None) -> bool:
    """True when the committed network ``name`` (or the file ``committed``) equals a fresh netconvert build of its
    sources."""
    with tempfile.TemporaryDirectory() as tmp:
        rebuilt = build(name, Path(tmp) / "rebuilt.net.xml")
        return comparable_text(rebuilt) == comparable_text(committed or net_file(name))


def env_with_sumo_home() -> dict:
    env = dict(os.environ)
    try:
        import sumo

        env.setdefault("SUMO_HOME", sumo.SUMO_HOME)
    except ImportError:
        pass
    return env

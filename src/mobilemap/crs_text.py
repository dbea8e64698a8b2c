"""CRS given as text: the definition forms pyproj parses directly, and exact names looked up in
PROJ's database.

``pyproj.CRS.from_user_input`` treats any other text as a name to search for, approximately,
through the whole database: 0.2-3 s for a text that names nothing (a typo in ``project.toml``, a
damaged LAS citation). Definitions (``EPSG:2154``, WKT, PROJJSON, PROJ strings, URNs) are parsed
without a search; a name (``"RGF93 v1 / Lambert-93"``, an ESRI alias as LAS files cite them) is
found here by an exact, case-insensitive match on the names and aliases of the database's CRSs.
"""

from __future__ import annotations

import functools
import re
import sqlite3
from pathlib import Path
from typing import Any

#: the forms of a CRS definition that pyproj parses without a database search
CRS_DEFINITION_FORM = re.compile(
    r"^\s*(?:[A-Za-z][A-Za-z0-9_]*:[A-Za-z0-9_.+-]+(?:\+[A-Za-z0-9_.]+)*"  # EPSG:2154, +5773
    r"|urn:ogc:def:crs:.+"
    r"|\+proj=.+|proj=.+"
    r"|[A-Z_]+(?:CRS|CS)\s*\[.+"  # WKT1 / WKT2
    r"|\{.+)\s*$",  # PROJJSON
    re.S,
)

_CRS_TABLES = ("geodetic_crs", "projected_crs", "vertical_crs", "compound_crs")


@functools.lru_cache(maxsize=1)
def _names() -> dict[str, tuple[str, str]]:
    """Lower-cased CRS name or alias -> (authority, code); non-deprecated entries win."""
    import pyproj

    db = Path(pyproj.datadir.get_data_dir()) / "proj.db"
    table: dict[str, tuple[str, str]] = {}
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        aliases = con.execute(
            "SELECT alt_name, auth_name, code FROM alias_name WHERE table_name IN (?, ?, ?, ?)",
            _CRS_TABLES,
        ).fetchall()
        for name, auth, code in aliases:
            table.setdefault(str(name).lower(), (str(auth), str(code)))
        for crs_table in _CRS_TABLES:  # names last, so that they override aliases
            rows = con.execute(
                f"SELECT name, auth_name, code FROM {crs_table} ORDER BY deprecated DESC"
            ).fetchall()
            for name, auth, code in rows:
                table[str(name).lower()] = (str(auth), str(code))
    finally:
        con.close()
    return table


def crs_from_name(name: str) -> Any:
    """The ``pyproj.CRS`` of an exact CRS name or alias of PROJ's database, else None."""
    import pyproj

    hit = _names().get(name.strip().lower())
    return None if hit is None else pyproj.CRS.from_authority(*hit)


def crs_from_text(text: str) -> Any:
    """A ``pyproj.CRS`` from a definition or an exact name, else None (never a fuzzy search).

    Raises ``pyproj.exceptions.CRSError`` for a definition pyproj cannot parse.
    """
    import pyproj

    if CRS_DEFINITION_FORM.match(text):
        return pyproj.CRS.from_user_input(text)
    return crs_from_name(text)

"""The FlightGear asset cache: Debian ``flightgear-data-base`` 1:2020.3.16+dfsg-1 (GPL-2+), a subset.

``ensure_cache()`` (``make assets``, ``python -m assets.fgdata``):

1. download: ``apt-get download flightgear-data-base=1:2020.3.16+dfsg-1`` into ``downloads/`` (kept, so a
   widened subset needs no new download; no root needed when apt's lists exist; when they do not and we
   are root, ``apt-get update -qq`` first; otherwise a one-line message says what to run);
2. check the package's name and version (``dpkg-deb -f``); any other version is refused;
3. extract, in **one pass** over ``data.tar.xz`` (``dpkg-deb --fsys-tarfile`` streamed into
   :mod:`tarfile`), only the members the subset rules below select; each file is written under a
   temporary name and renamed when complete;
4. write ``manifest.json`` last (package, version, subset id, sha256 and size of every file), so a
   killed run never counts as done and the next run simply redoes step 3 from the kept ``.deb``.

A valid manifest makes ``ensure_cache()`` return at once (sizes checked; ``--check`` re-hashes).

Subset rules (paths relative to ``usr/share/games/flightgear/``):

- ``Aircraft/c172p/``: the top-level ``*.xml`` (c172p.xml carries the model offsets), ``Models/*.ac``,
  ``Models/*.xml``, ``Models/*.png`` (exterior textures + normal maps) and ``Models/Liveries/``: every
  ``*.xml`` and the exterior textures (``fuselage*``, ``wing*``, ``tail*`` ``.png``) of every livery;
- ``Materials/``: everything (XML, ~1 MB; the resolver follows includes);
- ``Scenery/Terrain/<island bucket>/`` and ``Scenery/Objects/<bucket>/*.stg`` for the Hawaii buckets
  (``w160n10``, ``w160n20``): the packaged Hawaii scenery, terrain and airport ``.btg.gz`` tiles;
- ``Scenery/Airports/P/H/``: Hawaii's airport data (``PHNL.threshold.xml`` etc.: ICAO -> position);
- ``Textures/``: exactly the textures (all variants) that the materials resolver gives, in summer and
  winter, for the landclasses that occur in the extracted tiles, at each tile's centre. dpkg's data tar is
  sorted by path, so ``Materials/`` and ``Scenery/`` precede ``Textures/`` and the set is known when the
  first texture arrives (checked: a member out of that order stops the run with a clear error).
"""

from __future__ import annotations

import argparse
import fcntl
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tarfile
import time
from dataclasses import dataclass
from pathlib import Path

from vsaa.dataset import sha256_file

__all__ = [
    "CACHE_ROOT",
    "ENV_ROOT",
    "HAWAII_BUCKETS",
    "LICENCE",
    "PACKAGE",
    "SUBSET_ID",
    "VERSION",
    "CacheReport",
    "check_cache",
    "ensure_cache",
    "flightgear_root",
]

PACKAGE = "flightgear-data-base"
VERSION = "1:2020.3.16+dfsg-1"
LICENCE = "GPL-2+"
ENV_ROOT = "VSAA_FLIGHTGEAR_ROOT"
HAWAII_BUCKETS = ("w160n10", "w160n20")
# Bump when the subset rules change: a cache with another subset id is re-extracted from the kept .deb.
SUBSET_ID = "c172p+materials+hawaii-v1"
CACHE_ROOT = Path(__file__).resolve().parent / "cache" / "flightgear-2020.3.16"
_TAR_PREFIX = "usr/share/games/flightgear/"
_DEB_NAME = "flightgear-data-base_1%3a2020.3.16+dfsg-1_all.deb"


@dataclass(frozen=True)
class CacheReport:
    """What :func:`ensure_cache` did. Times in seconds, sizes in bytes."""

    root: Path
    downloaded: bool
    extracted: bool
    download_s: float
    extract_s: float
    n_files: int
    bytes_extracted: int
    deb_bytes: int

    def summary(self) -> str:
        if not self.extracted and not self.downloaded:
            return f"FlightGear assets up to date: {self.n_files} files, {self.bytes_extracted / 1e6:.1f} MB in {self.root}"
        return (f"FlightGear assets: download {self.download_s:.1f} s ({self.deb_bytes / 1e6:.0f} MB .deb"
                f"{'' if self.downloaded else ', kept from before'}), extraction {self.extract_s:.1f} s, "
                f"{self.n_files} files, {self.bytes_extracted / 1e6:.1f} MB in {self.root}")


def data_root(cache_root: Path = CACHE_ROOT) -> Path:
    """The FlightGear data tree inside a cache (``Aircraft/``, ``Materials/``, ``Scenery/``, ``Textures/``)."""
    return Path(cache_root) / "data"


def _manifest_path(cache_root: Path) -> Path:
    return Path(cache_root) / "manifest.json"


def flightgear_root(explicit: str | Path | None = None) -> Path:
    """The FlightGear data root to read from.

    Parameters
    ----------
    explicit : str or Path, optional
        A FlightGear data tree (e.g. ``/usr/share/games/flightgear``); wins over everything.

    Returns
    -------
    Path
        ``explicit``, else ``$VSAA_FLIGHTGEAR_ROOT``, else the cache's data tree (valid manifest needed).

    Raises
    ------
    FileNotFoundError
        The chosen tree lacks ``Materials/regions/materials.xml``, or the cache is missing/incomplete;
        the message says which and how to fix it (``make assets``).
    """
    for source, value in (("argument", explicit), (f"${ENV_ROOT}", os.environ.get(ENV_ROOT) or None)):
        if value is None:
            continue
        root = Path(value).expanduser()
        if not (root / "Materials" / "regions" / "materials.xml").is_file():
            raise FileNotFoundError(f"FlightGear root from {source}: {root} has no Materials/regions/materials.xml; "
                                    "expected a FlightGear data tree such as /usr/share/games/flightgear")
        return root
    problems = _quick_problems(CACHE_ROOT)
    if problems:
        raise FileNotFoundError(f"FlightGear asset cache {CACHE_ROOT} is not ready ({problems[0]}); "
                                f"run `make assets` (or set {ENV_ROOT} to an installed FlightGear data tree)")
    return data_root(CACHE_ROOT)


# ----------------------------------------------------------------------------- manifest

def _read_manifest(cache_root: Path) -> dict | None:
    p = _manifest_path(cache_root)
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def _quick_problems(cache_root: Path) -> list[str]:
    """Cheap validity test: manifest present, same package/version/subset, every file with its size."""
    m = _read_manifest(cache_root)
    if m is None:
        return [f"no manifest at {_manifest_path(cache_root)}"]
    if m.get("package") != PACKAGE or m.get("version") != VERSION:
        return [f"manifest is for {m.get('package')} {m.get('version')}, expected {PACKAGE} {VERSION}"]
    if m.get("subset") != SUBSET_ID:
        return [f"manifest subset {m.get('subset')!r} differs from {SUBSET_ID!r}"]
    root = data_root(cache_root)
    for rel, info in m.get("files", {}).items():
        try:
            if (root / rel).stat().st_size != info["size"]:
                return [f"{rel}: size differs from the manifest"]
        except OSError:
            return [f"{rel}: missing"]
    return []


def check_cache(cache_root: Path = CACHE_ROOT) -> list[str]:
    """Full verification: :func:`_quick_problems` plus the sha256 of every file. Empty list = valid."""
    problems = _quick_problems(cache_root)
    if problems:
        return problems
    m = _read_manifest(cache_root)
    root = data_root(cache_root)
    for rel, info in m["files"].items():
        if sha256_file(root / rel) != info["sha256"]:
            problems.append(f"{rel}: sha256 differs from the manifest")
    return problems


# ----------------------------------------------------------------------------- download

def _deb_fields(deb: Path) -> tuple[str, str]:
    if not Path(deb).is_file():
        raise ValueError(f"{deb}: no such file; expected the {PACKAGE} {VERSION} .deb")
    out = subprocess.run(["dpkg-deb", "-f", str(deb), "Package", "Version"], capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise ValueError(f"{deb}: not a readable Debian package ({out.stderr.strip()}); delete it and rerun")
    fields = dict(line.split(": ", 1) for line in out.stdout.strip().splitlines() if ": " in line)
    return fields.get("Package", ""), fields.get("Version", "")


def _check_deb(deb: Path) -> None:
    pkg, ver = _deb_fields(deb)
    if (pkg, ver) != (PACKAGE, VERSION):
        raise ValueError(f"{deb}: package {pkg} version {ver} is refused; this code is written for {PACKAGE} "
                         f"{VERSION} (the c172p measurements and the subset rules depend on it). Remove the file "
                         f"or pass a {VERSION} package")


def _download(downloads: Path, quiet: bool) -> Path:
    downloads.mkdir(parents=True, exist_ok=True)
    tmp = downloads / ".partial"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    spec = f"{PACKAGE}={VERSION}"
    cmd = ["apt-get", "download", "-q", spec]
    if shutil.which("apt-get") is None:
        raise RuntimeError(f"apt-get not found: fetch the Debian package {spec} by hand and put it in {downloads}")
    for attempt in range(2):
        r = subprocess.run(cmd, cwd=tmp, capture_output=quiet, text=True, check=False)
        if r.returncode == 0:
            break
        if attempt == 0 and os.geteuid() == 0:
            # no (or stale) package lists: refresh them once, we are allowed to
            subprocess.run(["apt-get", "update", "-qq"], check=False)
            continue
        hint = ("run `sudo apt-get update` (apt's package lists are missing or lack it), then `make assets`"
                if os.geteuid() != 0 else "check that a Debian archive carrying it is in apt's sources")
        raise RuntimeError(f"apt-get download {spec} failed; {hint}")
    debs = list(tmp.glob("*.deb"))
    if len(debs) != 1:
        raise RuntimeError(f"apt-get download {spec} left {len(debs)} .deb files in {tmp}; expected 1")
    final = downloads / debs[0].name
    os.replace(debs[0], final)
    shutil.rmtree(tmp, ignore_errors=True)
    return final


def _find_deb(downloads: Path) -> Path | None:
    if not downloads.is_dir():
        return None
    for deb in sorted(downloads.glob(f"{PACKAGE}_*.deb")):
        _check_deb(deb)   # a different version in the download dir is refused, loudly
        return deb
    return None


# ----------------------------------------------------------------------------- subset rules

def _rule(rel: str) -> str | None:
    """Why a member (path relative to the FlightGear root) is extracted, or None. Textures: 'texture'."""
    parts = rel.split("/")
    if parts[0] == "Aircraft" and len(parts) > 2 and parts[1] == "c172p":
        sub = parts[2:]
        if len(sub) == 1 and sub[0].endswith(".xml"):
            return "c172p: aircraft definition (model offsets)"
        if sub[0] == "Models" and len(sub) == 2 and sub[1].rsplit(".", 1)[-1] in ("ac", "xml", "png"):
            return "c172p: model, its XML and default textures"
        if sub[:2] == ["Models", "Liveries"] and len(sub) >= 3:
            name = sub[-1]
            if name.endswith(".xml"):
                return "c172p: livery definition"
            if name.endswith(".png") and name.split(".")[0].split("-")[0] in ("fuselage", "wing", "tail"):
                return "c172p: livery exterior texture"
        return None
    if parts[0] == "Materials":
        return "materials"
    if parts[0] == "Scenery" and len(parts) > 2:
        if parts[1] == "Terrain" and parts[2] in HAWAII_BUCKETS:
            return "scenery: Hawaii terrain tiles"
        if parts[1] == "Objects" and parts[2] in HAWAII_BUCKETS and rel.endswith(".stg"):
            return "scenery: Hawaii object placement"
        if parts[1] == "Airports" and parts[2:4] == ["P", "H"]:
            return "scenery: Hawaii airports"
        return None
    if parts[0] == "Textures":
        return "texture"
    return None


class _TextureSelector:
    """Decides which Textures/ members are needed, from the materials and tiles extracted so far."""

    def __init__(self, staging_root: Path):
        self.root = staging_root
        self.landclasses: set[str] = set()
        self.places: set[tuple[float, float]] = set()
        self.needed: set[str] | None = None

    def saw_tile(self, path: Path) -> None:
        from assets.btg import read_btg
        from vsaa.geodesy import geodetic_from_ecef
        tile = read_btg(path)
        self.landclasses.update(tile.materials)
        lat, lon, _ = geodetic_from_ecef(tile.center_ecef_m)
        self.places.add((round(lat, 3), round(lon, 3)))

    def wants(self, rel_in_textures: str) -> bool:
        if self.needed is None:
            from assets.fgmaterials import load_material_defs, textures_needed
            load_material_defs.cache_clear()
            self.needed = textures_needed(self.root, sorted(self.places), self.landclasses)
        return rel_in_textures in self.needed


def _extract(deb: Path, cache_root: Path, quiet: bool) -> dict[str, dict]:
    root = data_root(cache_root)
    root.mkdir(parents=True, exist_ok=True)
    sel = _TextureSelector(root)
    files: dict[str, dict] = {}
    proc = subprocess.Popen(["dpkg-deb", "--fsys-tarfile", str(deb)], stdout=subprocess.PIPE)
    try:
        with tarfile.open(fileobj=proc.stdout, mode="r|") as tar:
            for member in tar:
                name = member.name.removeprefix("./")
                if not name.startswith(_TAR_PREFIX) or not member.isfile():
                    continue
                rel = name[len(_TAR_PREFIX):]
                why = _rule(rel)
                if why is None:
                    continue
                if why == "texture":
                    if not sel.wants(rel[len("Textures/"):]):
                        continue
                elif sel.needed is not None and rel.startswith(("Materials/", "Scenery/")):
                    raise RuntimeError(f"{deb}: member {rel} comes after Textures/ in the data tar; the one-pass "
                                       "texture selection needs a path-sorted tar (as dpkg builds them)")
                dest = root / rel
                dest.parent.mkdir(parents=True, exist_ok=True)
                tmp = dest.with_name(dest.name + ".part")
                h = hashlib.sha256()
                src = tar.extractfile(member)
                with open(tmp, "wb") as out:
                    while chunk := src.read(1 << 20):
                        h.update(chunk)
                        out.write(chunk)
                os.replace(tmp, dest)
                files[rel] = {"sha256": h.hexdigest(), "size": member.size}
                if rel.startswith("Scenery/Terrain/") and rel.endswith(".btg.gz"):
                    sel.saw_tile(dest)
    finally:
        if proc.stdout:
            proc.stdout.close()
        rc = proc.wait()
    if rc not in (0, -13):   # -13: SIGPIPE if we stopped reading early (never on success)
        raise RuntimeError(f"dpkg-deb --fsys-tarfile {deb} exited with {rc}")
    if sel.needed is None:
        raise RuntimeError(f"{deb}: no Textures/ members found; expected the FlightGear data tree")
    missing = sorted(t for t in sel.needed if f"Textures/{t}" not in files)
    if missing and not quiet:
        print(f"note: {len(missing)} texture(s) named by the materials are not in the package: "
              f"{', '.join(missing[:5])}{' ...' if len(missing) > 5 else ''}", file=sys.stderr)
    return files


def ensure_cache(cache_root: Path = CACHE_ROOT, *, deb: Path | None = None, quiet: bool = False) -> CacheReport:
    """Make the asset cache complete (download and extract when needed; idempotent).

    Parameters
    ----------
    cache_root : Path
        Cache directory (default ``assets/cache/flightgear-2020.3.16``).
    deb : Path, optional
        Use this ``.deb`` instead of downloading (its version is checked).
    quiet : bool
        Silence apt-get's progress output.

    Returns
    -------
    CacheReport

    Raises
    ------
    ValueError
        A manifest or ``.deb`` of another package version (the message says what to remove).
    RuntimeError
        The download failed (with the command to run) or the package's data tar is unreadable.
    """
    cache_root = Path(cache_root)
    m = _read_manifest(cache_root)
    if m is not None and (m.get("package"), m.get("version")) != (PACKAGE, VERSION):
        raise ValueError(f"{_manifest_path(cache_root)}: cache holds {m.get('package')} {m.get('version')}; this code "
                         f"needs {PACKAGE} {VERSION}. Remove {cache_root} and run `make assets` again")
    if not _quick_problems(cache_root):
        files = m["files"]
        return CacheReport(cache_root, False, False, 0.0, 0.0, len(files), sum(f["size"] for f in files.values()), 0)
    cache_root.mkdir(parents=True, exist_ok=True)
    # one writer at a time (two `make test`s, render shards): the second waits, then finds the cache done
    with open(cache_root / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        m = _read_manifest(cache_root)
        if m is not None and not _quick_problems(cache_root):
            files = m["files"]
            return CacheReport(cache_root, False, False, 0.0, 0.0, len(files),
                               sum(f["size"] for f in files.values()), 0)
        return _build(cache_root, deb, quiet)


def _build(cache_root: Path, deb: Path | None, quiet: bool) -> CacheReport:
    downloads = cache_root / "downloads"
    t0 = time.perf_counter()
    downloaded = False
    if deb is None:
        deb = _find_deb(downloads)
        if deb is None:
            deb = _download(downloads, quiet)
            downloaded = True
    deb = Path(deb)
    _check_deb(deb)
    t1 = time.perf_counter()
    manifest = _manifest_path(cache_root)
    manifest.unlink(missing_ok=True)   # from here on the cache is not valid until the pass completes
    files = _extract(deb, cache_root, quiet)
    t2 = time.perf_counter()
    # files of an older, wider subset would be stale: drop what the manifest does not list
    root = data_root(cache_root)
    for p in sorted(root.rglob("*"), reverse=True):
        rel = p.relative_to(root).as_posix()
        if p.is_file() and rel not in files:
            p.unlink()
        elif p.is_dir() and not any(p.iterdir()):
            p.rmdir()
    body = {"package": PACKAGE, "version": VERSION, "licence": LICENCE, "subset": SUBSET_ID,
            "deb": deb.name, "deb_bytes": deb.stat().st_size, "download_s": round(t1 - t0, 2),
            "extract_s": round(t2 - t1, 2), "files": files}
    tmp = manifest.with_name(manifest.name + ".part")
    tmp.write_text(json.dumps(body, indent=1, sort_keys=True))
    os.replace(tmp, manifest)
    return CacheReport(cache_root, downloaded, True, t1 - t0, t2 - t1, len(files),
                       sum(f["size"] for f in files.values()), deb.stat().st_size)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m assets.fgdata", description=__doc__.split("\n")[0])
    ap.add_argument("--root", type=Path, default=CACHE_ROOT, help="cache directory (default: %(default)s)")
    ap.add_argument("--deb", type=Path, default=None, help="use this .deb instead of downloading")
    ap.add_argument("--check", action="store_true", help="verify every file's sha256 against the manifest")
    args = ap.parse_args(argv)
    try:
        if args.check:
            problems = check_cache(args.root)
            if problems:
                print(f"FlightGear asset cache {args.root}: {len(problems)} problem(s): {problems[0]}")
                return 1
            m = _read_manifest(args.root)
            print(f"FlightGear asset cache {args.root}: {len(m['files'])} files verified ({PACKAGE} {VERSION})")
            return 0
        print(ensure_cache(args.root, deb=args.deb).summary())
        return 0
    except (ValueError, RuntimeError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())

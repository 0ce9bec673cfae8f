"""Dataset registry: public address, sha256, licence and citation of every third-party file.

Files are downloaded on first use into a cache directory (``$GAITPREDICT_DATA``, else the user's
cache dir) and verified by sha256; a file that does not match is deleted and reported.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import urllib.error
import urllib.request
from dataclasses import dataclass
from pathlib import Path

from gaitpredict.errors import GaitError


@dataclass(frozen=True)
class DataFile:
    """One third-party file: where it lives in its source and its sha256."""

    name: str
    source_path: str
    sha256: str
    #: Files derived by the data's publisher tooling rather than stored in the source repository
    #: have no public address and can only be imported.
    downloadable: bool = True


@dataclass(frozen=True)
class Dataset:
    """A registered dataset: its files, public base address, licence and citation."""

    name: str
    base_url: str
    files: tuple[DataFile, ...]
    licence: str
    citation: str

    def file(self, name: str) -> DataFile:
        for f in self.files:
            if f.name == name:
                return f
        raise GaitError(f"dataset {self.name}: no file {name!r} (has: {', '.join(f.name for f in self.files)})")


FALISSE_COMMIT = "5fa3929fa9ba29d5c057c16b18671a017d8f15c1"
OPENSIM_MODELS_COMMIT = "20a888b9655e73fb84963d6e03eee3752cf6074b"

DATASETS: dict[str, Dataset] = {
    "falisse2019": Dataset(
        name="falisse2019",
        base_url=f"https://raw.githubusercontent.com/antoinefalisse/3dpredictsim/{FALISSE_COMMIT}/",
        files=(
            DataFile("ExperimentalData.mat", "ExperimentalData/ExperimentalData.mat",
                     "40732396d504bf56b201b507eb819d9a1759b0c04fc537d43dacb8e817a1baf8"),
            DataFile("ExperimentalData_README.md", "ExperimentalData/README.md",
                     "6c9bff0ed466f4a5002a9bb506235950a4ce06a946e8a2b94d7459d2092f3a96"),
            DataFile("IK_average_walking_FGC.mat", "OpenSimModel/subject1/IK/IK_average_walking_FGC.mat",
                     "14e19e82f57cda414ba8f2deff31fa4bcde00737f12612de06f64af9582cdc20"),
            DataFile("subject1.osim", "OpenSimModel/subject1/subject1.osim",
                     "3b223f733293fc16f5c20cf7e74091d78ec61f3d451c91655498c71d5118e6e9"),
        ),
        licence="MIT (copyright 2019 antoinefalisse); OpenSim model credits gait2392 (Delp et al. 1990; "
        "Anderson & Pandy), CC BY 3.0",
        citation="Falisse A. et al. (2019), Rapid predictive simulations with complex musculoskeletal "
        "models suggest that diverse healthy and pathological human gaits can emerge from similar "
        "control strategies, J. R. Soc. Interface 16:20190402.",
    ),
    # A second subject as a user brings one: a scaled gait2392 model, one walking trial's IK and GRF.
    "opensim-gait2392": Dataset(
        name="opensim-gait2392",
        base_url=f"https://raw.githubusercontent.com/opensim-org/opensim-models/{OPENSIM_MODELS_COMMIT}/",
        files=(
            DataFile("subject01_simbody.osim", "Pipelines/Gait2392_Simbody/OutputReference/subject01_simbody.osim",
                     "ef730504071b83893617909c1096a880adc595ebaf072ce0ca3479ccfae009d8"),
            DataFile("subject01_walk1_ik.mot", "Pipelines/Gait2392_Simbody/subject01_walk1_ik.mot",
                     "1b58484bbee8307698dda2ac68c8ceaf50761d051dec12119188f4c358e2f42b"),
            DataFile("subject01_walk1_grf.mot", "Pipelines/Gait2392_Simbody/subject01_walk1_grf.mot",
                     "c3b5b46c64e958832f402687c328ca0f6fe132ebd8ccdf613600c5422d4a2a81"),
            DataFile("subject01_walk1_grf.xml", "Pipelines/Gait2392_Simbody/subject01_walk1_grf.xml",
                     "5de34ed574eac4bcca75cd8a675291a42cc194bfb331ce52bcf3e4a1ede9e205"),
        ),
        licence="CC BY 3.0 (model credits: Delp et al. 1990; Thelen, Seth, Anderson, Delp; Anderson & Pandy "
        "1999, 2001)",
        citation="OpenSim's gait tutorial subject01 (opensim-org/opensim-models, Pipelines/Gait2392_Simbody); "
        "Delp S.L. et al. (1990), An interactive graphics-based model of the lower extremity to study "
        "orthopaedic surgical procedures, IEEE Trans. Biomed. Eng. 37:757-767.",
    ),
}


def dataset(name: str) -> Dataset:
    """The registered dataset called ``name``."""
    try:
        return DATASETS[name]
    except KeyError:
        raise GaitError(f"unknown dataset {name!r}; registered: {', '.join(sorted(DATASETS))}") from None


def cache_dir() -> Path:
    """Root of the data cache: ``$GAITPREDICT_DATA`` or the platform's user cache directory."""
    env = os.environ.get("GAITPREDICT_DATA")
    if env:
        return Path(env)
    import platformdirs

    return Path(platformdirs.user_cache_dir("gaitpredict")) / "data"


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def cached_path(name: str, filename: str, *, root: Path | None = None) -> Path:
    return (root or cache_dir()) / name / filename


def is_cached(name: str, filename: str, *, root: Path | None = None) -> bool:
    p = cached_path(name, filename, root=root)
    return p.is_file() and sha256_of(p) == dataset(name).file(filename).sha256


def _import_hint(name: str) -> str:
    return f"import a local copy with: gaitpredict data import {name} PATH"


def download(url: str, dest: Path, sha256: str, *, progress: bool = True, timeout_s: float = 30.0) -> Path:
    """Download ``url`` to ``dest`` and verify its sha256; the partial or bad file is never kept."""
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(dest.name + ".part")
    h = hashlib.sha256()
    try:
        with urllib.request.urlopen(url, timeout=timeout_s) as resp, open(tmp, "wb") as out:
            total = int(resp.headers.get("Content-Length") or 0)
            done = 0
            while block := resp.read(1 << 16):
                out.write(block)
                h.update(block)
                done += len(block)
                if progress and sys.stderr.isatty():
                    pct = f"{100 * done / total:5.1f}%" if total else f"{done / 1e6:.1f} MB"
                    print(f"\r  {dest.name}: {pct}", end="", file=sys.stderr)
        if progress and sys.stderr.isatty():
            print(file=sys.stderr)
    except (urllib.error.URLError, OSError, TimeoutError) as exc:
        tmp.unlink(missing_ok=True)
        reason = getattr(exc, "reason", exc)
        if isinstance(exc, urllib.error.HTTPError):
            reason = f"HTTP {exc.code} {exc.reason}"
        raise GaitError(f"cannot download {url}: {reason}") from None
    if h.hexdigest() != sha256:
        tmp.unlink(missing_ok=True)
        raise GaitError(f"{url}: sha256 mismatch (expected {sha256}, got {h.hexdigest()}); file not kept")
    tmp.replace(dest)
    return dest


def fetch(name: str, filename: str | None = None, *, root: Path | None = None,
          base_url: str | None = None, progress: bool = True) -> list[Path]:
    """Ensure the dataset's files (or one of them) are in the cache; download what is missing."""
    ds = dataset(name)
    files = [ds.file(filename)] if filename else list(ds.files)
    paths = []
    for f in files:
        dest = cached_path(name, f.name, root=root)
        if dest.is_file():
            if sha256_of(dest) == f.sha256:
                paths.append(dest)
                continue
            raise GaitError(f"{dest}: sha256 mismatch with the registry; delete it or re-import ({_import_hint(name)})")
        if not f.downloadable:
            raise GaitError(f"{name}/{f.name} is not in the cache ({dest}) and has no public address; "
                            + _import_hint(name))
        try:
            paths.append(download((base_url or ds.base_url) + f.source_path, dest, f.sha256, progress=progress))
        except GaitError as exc:
            raise GaitError(f"{exc}; offline? {_import_hint(name)}") from None
    return paths


def path(name: str, filename: str) -> Path:
    """Path of one dataset file in the cache, downloading it first if needed."""
    return fetch(name, filename, progress=True)[0]


def import_local(name: str, source: Path, *, root: Path | None = None) -> list[Path]:
    """Copy a local copy of the dataset (a folder holding its files) into the cache, verified."""
    ds = dataset(name)
    source = Path(source)
    if not source.is_dir():
        raise GaitError(f"{source}: expected a folder holding the files of {name}")
    copied = []
    for f in ds.files:
        src = source / f.name
        if not src.is_file():
            raise GaitError(f"{src}: missing (expected file {f.name} of dataset {name})")
        if sha256_of(src) != f.sha256:
            raise GaitError(f"{src}: sha256 mismatch (expected {f.sha256}); not imported")
        dest = cached_path(name, f.name, root=root)
        if dest.resolve() != src.resolve():
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dest)
        copied.append(dest)
    return copied

"""Download the 2Dletters files from their public source and check them against pinned hashes.

The files come from the public GitHub repository :data:`SOURCE_REPO` at the fixed commit
:data:`SOURCE_COMMIT`, folder :data:`SOURCE_DIR`. Every file is checked against the SHA-256 in
:data:`SHA256` before it is given its final name, so a file under its final name in the cache is
always a good one: downloads go to a temporary file in the destination folder, are hashed, and
are moved into place with :func:`os.replace` only when the hash matches.

Only the standard library is used (``urllib``), so fetching needs no extra dependency.
"""

from __future__ import annotations

import hashlib
import http.client
import os
import tempfile
import urllib.error
import urllib.request
from collections.abc import Callable, Iterable
from pathlib import Path

from .dataset import DataError
from .letters2d import LETTERS

SOURCE_REPO = "itohdak/pbdlib-python"
SOURCE_COMMIT = "d2462848daa6c70e2d07d6e2c292b803b8113cf0"
SOURCE_DIR = "pbdlib/data/2Dletters"
DEFAULT_BASE_URL = (
    f"https://raw.githubusercontent.com/{SOURCE_REPO}/{SOURCE_COMMIT}/{SOURCE_DIR}"
)
"""Files are at ``f"{DEFAULT_BASE_URL}/{letter}.mat"``."""

CACHE_ENV_VAR = "TELESEG_CACHE"


SHA256: dict[str, str] = {
    "A.mat": "f8559c2ddd915b426b7fd76aab11f9323fa10e9a71fbc67c7cde646732c88750",
    "B.mat": "6d5693143751500ffa527aafe21e8d4d6237c523b7727f43d9f4670143cc73d6",
    "C.mat": "517dd49765e3fc80c0640a492c3cd2d81e83607c5abeafefd14d3bf7f3f4cdbb",
    "D.mat": "dce8b02741689eca12c8b81493e41c5d17465bd91a824ae9a96794764c52c3cc",
    "E.mat": "06a0ac8055271569340b749f00baa23f1e7c080629e9e700be87f06992183fd5",
    "F.mat": "13803e783acc4dfefc7cf6c4dd8ce46469f09d84caf1a2aa93f7463b525a94a7",
    "G.mat": "d8b467d0d08e1d35998cde9d3bb1b5a3f714f9d501a7358ac6995f5478b8a061",
    "H.mat": "ec000c54f0b5a18259d58558006511e8e2fac57a1309a904ca5db431ae28d35e",
    "I.mat": "c292a491b760ccbf1628a2c33661ca4654c0df21ae534cc87a0d5efec5aa0728",
    "J.mat": "57786b660b2e66b9cbeba773e7c41aed10e8bf7220b6400a99e739d2db4029f8",
    "K.mat": "6cdccef26075b95e8b9f0eb159bcbf620e64f0cfda5e4bc35000623a8ee43d78",
    "L.mat": "ca858fc78df57c378f0022253b27912977275bfdde82c4e886fb61e1f0256d83",
    "M.mat": "8dafce8ab30d3db594b630e1201a5f173e7555434ba3edb8d3061e1268073b6b",
    "N.mat": "1d0ce45df943e047a84a06affa28fb405cf551293fdbbe116808ac6f6a11738f",
    "O.mat": "3723183d22d71dfb8bbdec27bc9c12f710cfe7ac0361edf43d220f174351b720",
    "P.mat": "372c07bfa684a3bafd18ee9d5020c1394f81c7d0673b561b55f085b19743a5af",
    "Q.mat": "c97e9c8dbd6892dca560a25c65bf54daede2c58ba4365c9534f2a9c4978851c9",
    "R.mat": "fb56dab7f8c0837380c75ec5f6f885b66940b81d9de48a924a4c17b5ae1b5857",
    "S.mat": "f91278fc438c25dfdf163a1861e050798ed2d7578a7ba8dc89eab6683efad1fc",
    "T.mat": "99955b2d9f727a09308911768e52e32b2bf96b4491dc0c27f36fea6704dd7250",
    "U.mat": "6ad63205337cd27c37a69d477ea5a5ddf8e20043bdab20514b45a7b15934b2bb",
    "V.mat": "8dddac610482657afe81e8f6e03cda04b22a94be36156ff0e5a43ce2b1572edb",
    "W.mat": "b3b15b8a10168b7e33c4934475ce9f325186712549e386d55d01f474b9bc5141",
    "X.mat": "07de84160ab0dd3014ece968f7eaf52435ca1ccf794b75fec21932264db97ec1",
    "Y.mat": "44a94a8d3a9818db058ce4b16a13b588235a1e4785fcc875f2a172ea4347015f",
    "Z.mat": "89bb6188411b20c4341f1219776c3f3fc6f963ab5b884589aff69f07f8ff0dd6",
}

_CHUNK = 1 << 16

Progress = Callable[[str, str], None]


class FetchError(DataError):
    """One or more files could not be fetched or failed their hash check.

    ``failures`` maps each failed file name to a one-line reason.
    """

    def __init__(self, message: str, failures: dict[str, str] | None = None) -> None:
        super().__init__(message)
        self.failures = dict(failures or {})


def default_cache_dir() -> Path:
    """Where ``teleseg data fetch`` puts the 2Dletters files by default.

    ``$TELESEG_CACHE`` if set, else ``$XDG_CACHE_HOME/teleseg/2Dletters``, else
    ``~/.cache/teleseg/2Dletters``.
    """
    env = os.environ.get(CACHE_ENV_VAR)
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    if xdg:
        return Path(xdg).expanduser() / "teleseg" / "2Dletters"
    return Path.home() / ".cache" / "teleseg" / "2Dletters"


def sha256_file(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(_CHUNK), b""):
            h.update(chunk)
    return h.hexdigest()


def _file_names(letters: Iterable[str]) -> list[str]:
    names = []
    for L in letters:
        name = L if str(L).endswith(".mat") else f"{L}.mat"
        if name not in SHA256:
            raise ValueError(f"unknown 2Dletters file {name!r}; known: A.mat .. Z.mat")
        names.append(name)
    return names


def _file_status(path: Path, expected: str) -> str:
    if not path.is_file():
        return "missing"
    try:
        return "ok" if sha256_file(path) == expected else "corrupt"
    except OSError:
        return "corrupt"


def verify_2dletters(root: str | os.PathLike | None = None,
                     letters: Iterable[str] = LETTERS) -> dict[str, str]:
    """Status of each file under ``root`` (default :func:`default_cache_dir`).

    Returns a dict ``{"A.mat": "ok" | "missing" | "corrupt", ...}``; ``corrupt`` means the file
    exists but its SHA-256 differs from the pinned one (or it cannot be read).
    """
    root = default_cache_dir() if root is None else Path(root)
    return {name: _file_status(root / name, SHA256[name]) for name in _file_names(letters)}


def _download(url: str, tmp: Path, timeout: float) -> None:
    with urllib.request.urlopen(url, timeout=timeout) as resp, open(tmp, "wb") as out:
        length = resp.headers.get("Content-Length")
        n = 0
        for chunk in iter(lambda: resp.read(_CHUNK), b""):
            out.write(chunk)
            n += len(chunk)
        if length is not None and length.isdigit() and n != int(length):
            raise OSError(f"incomplete download: got {n} of {length} bytes")


def _fetch_one(name: str, dest: Path, base_url: str, timeout: float) -> str | None:
    """Download ``name`` into ``dest``; return None on success or the reason it failed."""
    expected = SHA256[name]
    url = f"{base_url.rstrip('/')}/{name}"
    fd, tmp_name = tempfile.mkstemp(prefix=f".{name}.", suffix=".part", dir=dest)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        try:
            _download(url, tmp, timeout)
        except urllib.error.HTTPError as exc:
            return f"{url}: HTTP error {exc.code} {exc.reason}"
        except urllib.error.URLError as exc:
            return f"{url}: URL error {exc.reason}"
        except (OSError, ValueError, http.client.HTTPException) as exc:
            # timeouts, connection resets, short reads (IncompleteRead), malformed URLs
            return f"{url}: download failed ({exc})"
        actual = sha256_file(tmp)
        if actual != expected:
            return f"{url}: SHA-256 mismatch, expected {expected}, got {actual}"
        os.replace(tmp, dest / name)
        return None
    finally:
        tmp.unlink(missing_ok=True)


def fetch_2dletters(dest: str | os.PathLike | None = None, base_url: str = DEFAULT_BASE_URL,
                    letters: Iterable[str] = LETTERS, timeout: float = 30.0,
                    progress: Progress | None = None) -> Path:
    """Download the 2Dletters files into ``dest`` (default :func:`default_cache_dir`).

    For each file: if it is already present with the pinned hash it is skipped; otherwise it
    is downloaded from ``f"{base_url}/{name}"`` to a temporary file in ``dest``, its SHA-256
    is checked, and only then is it renamed into place. A pre-existing file with a wrong hash is
    deleted and downloaded again. A file that fails (HTTP/URL error, truncated, wrong hash) is
    never left under its final name. All files are tried; afterwards a :class:`FetchError`
    listing every failure is raised if there was any.

    ``progress(name, status)`` is called for each file with status ``"ok"`` (already present),
    ``"corrupt"`` (present with a wrong hash, will be replaced), ``"downloading"``,
    ``"downloaded"`` or ``"failed: <reason>"``.

    Returns the destination folder.
    """
    dest = default_cache_dir() if dest is None else Path(dest)
    names = _file_names(letters)
    dest.mkdir(parents=True, exist_ok=True)

    def report(name: str, status: str) -> None:
        if progress is not None:
            progress(name, status)

    failures: dict[str, str] = {}
    for name in names:
        final = dest / name
        status = _file_status(final, SHA256[name])
        if status == "ok":
            report(name, "ok")
            continue
        if status == "corrupt":
            report(name, "corrupt")
            final.unlink(missing_ok=True)
        report(name, "downloading")
        reason = _fetch_one(name, dest, base_url, timeout)
        if reason is None:
            report(name, "downloaded")
        else:
            if status == "corrupt":
                reason += f" (the existing {name} had a wrong hash and was deleted)"
            failures[name] = reason
            report(name, f"failed: {reason}")

    if failures:
        lines = "\n".join(f"  {name}: {why}" for name, why in failures.items())
        raise FetchError(f"could not fetch {len(failures)} of {len(names)} 2Dletters file(s) "
                         f"into {dest}:\n{lines}", failures)
    return dest

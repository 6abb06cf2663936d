"""
Checks shared by the readers of map, model and policy files.

Each raises ValueError naming the bad key or value; the readers prefix the file name and
re-raise their own error type.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Collection, Dict, Iterable, Union
import zipfile

import numpy as np

PathLike = Union[str, Path]  # how every file-reading function takes its path

KIND_NAMES = {'f': 'float', 'i': 'integer', 'u': 'integer', 'U': 'string'}


def read_npz_arrays(path: Path) -> Dict[str, np.ndarray]:
    """
    Every array of the ``.npz`` archive at ``path`` (no pickled objects).

    OSError if unreadable.
    """
    with path.open('rb') as stream:
        if not zipfile.is_zipfile(stream):
            raise ValueError('not a .npz archive (not a zip file)')
        stream.seek(0)
        try:
            with np.load(stream, allow_pickle=False) as archive:
                arrays = {key: archive[key] for key in archive.files}
        except (ValueError, EOFError, zipfile.BadZipFile) as error:
            raise ValueError(f'not a readable .npz archive ({error})') from None
    # np.load hands back the raw bytes of a member that is not a .npy file.
    not_arrays = sorted(key for key, value in arrays.items() if not isinstance(value, np.ndarray))
    if not_arrays:
        raise ValueError(f'not a readable .npz archive ({", ".join(not_arrays)} not .npy arrays)')
    return arrays


def check_keys(
    keys: Iterable[object], required: Collection[str], optional: Collection[str], what: str
) -> None:
    """
    Raise ValueError unless ``keys`` is an allowed set of keys.

    ``keys`` must hold every ``required`` key and nothing beyond ``optional`` ones.
    """
    keys = list(keys)
    unknown = [str(key) for key in keys if key not in required and key not in optional]
    if unknown:
        expected = ', '.join([*required, *optional])
        raise ValueError(f'unknown key(s) in {what}: {", ".join(unknown)} (expected {expected})')
    missing = [key for key in required if key not in keys]
    if missing:
        raise ValueError(f'missing key(s) in {what}: {", ".join(missing)}')


def npz_scalar(array: np.ndarray, key: str, kinds: str) -> object:
    """
    Return the Python value of a 0-d array whose dtype kind is one of ``kinds``.

    Numpy kind codes.
    """
    if array.ndim != 0 or array.dtype.kind not in kinds:
        expected = ' or '.join(sorted({KIND_NAMES[kind] for kind in kinds}))
        raise ValueError(
            f'{key} must be a single {expected}, got a {array.dtype} array of shape {array.shape}'
        )
    return array.item()


def check_output_target(path: PathLike) -> None:
    """
    Raise ValueError unless ``path`` can take an output file of ours.

    A new path or a regular file, in a writable directory (a file is replaced by a rename or
    rewritten, so its own mode does not matter). Devices, directories and other special files
    are never replaced.
    """
    path = Path(path)
    check_not_special_file(path)
    directory = path.parent
    if not directory.is_dir():
        raise ValueError(f'cannot write {path}: its directory does not exist')
    if not os.access(directory, os.W_OK | os.X_OK):
        raise ValueError(f'cannot write {path}: its directory {directory} is not writable')


def check_not_special_file(path: Path) -> None:
    """Raise ValueError when ``path`` exists and is not a regular file (a device, a directory)."""
    if path.exists() and not path.is_file():
        raise ValueError(f'cannot write {path}: not a regular file')

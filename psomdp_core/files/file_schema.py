"""
Checks shared by the readers and writers of map, model and policy files.

Each raises ValueError naming the bad key or value; the readers prefix the file name and
re-raise their own error type. Files are read only when they are regular files (never a
device, a pipe or a directory, also behind a symlink), and every read is bounded: text files
by :data:`MAX_TEXT_BYTES`, the arrays of an archive by the sizes its members really have.
An output never replaces a file the same command reads (:func:`check_output_not_input`).
"""

from __future__ import annotations

from collections.abc import Hashable
import math
import os
from pathlib import Path
import re
import stat
import sys
from typing import Collection, Dict, Iterable, Optional, Union
import zipfile
import zlib

import numpy as np
from psomdp_core.solvers.memory import check_memory
import yaml

PathLike = Union[str, Path]  # how every file-reading function takes its path

KIND_NAMES = {'f': 'float', 'i': 'integer', 'u': 'integer', 'U': 'string'}
MAX_TEXT_BYTES = 16 * 2**20
"""The largest YAML file read, in bytes (a text grid of 4000 × 4000 cells)."""
NPY_MAGIC = b'\x93NUMPY'
NPY_SUFFIX = '.npy'
FILE_KINDS = (
    (stat.S_ISDIR, 'a directory'),
    (stat.S_ISCHR, 'a character device'),
    (stat.S_ISBLK, 'a block device'),
    (stat.S_ISFIFO, 'a pipe'),
    (stat.S_ISSOCK, 'a socket'),
)


MERGE_TAG = 'tag:yaml.org,2002:merge'


class YamlLoader(getattr(yaml, 'CSafeLoader', yaml.SafeLoader)):  # libyaml's parser if present
    """
    PyYAML's safe loader, reading every number map_server (yaml-cpp) reads as one.

    YAML 1.1 needs a dot in a float, so PyYAML reads ``5e-2`` and ``1e-12`` as strings;
    YAML 1.2 and yaml-cpp read them as numbers, and so does this loader. A mapping that holds
    a key twice is refused (PyYAML keeps the last silently; YAML forbids it), and so is an
    integer of more decimal digits than Python reads (``sys.get_int_max_str_digits()``, 4300),
    with its line (Python's own message named neither the key nor the line).
    """

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        """Return the mapping of ``node``; raise ConstructorError for a key given twice."""
        seen = set()
        for key_node, _ in node.value:
            if key_node.tag == MERGE_TAG:  # ``<<: {…}``: its keys may be given again
                continue
            key = self.construct_object(key_node, deep=True)
            if not isinstance(key, Hashable):  # refused by PyYAML itself
                continue
            if key in seen:
                mark = key_node.start_mark
                raise yaml.constructor.ConstructorError(
                    None, None, f'key {key!r} given twice (again at line {mark.line + 1})'
                )
            seen.add(key)
        return super().construct_mapping(node, deep)

    def construct_yaml_int(self, node: yaml.ScalarNode) -> int:
        """
        Return the integer of ``node``; ConstructorError for one of more digits than Python reads.

        In any base: a hexadecimal integer is read whatever its length, but has no decimal text
        (every message that showed it would fail).
        """
        digits = sys.get_int_max_str_digits()
        try:
            value = super().construct_yaml_int(node)
        except ValueError as error:
            if 'digits' not in str(error):  # not the limit: PyYAML's own error
                raise
            value = None
        if value is None or (digits and abs(value) >= 10**digits):
            mark = node.start_mark
            raise yaml.constructor.ConstructorError(
                None,
                None,
                f'an integer of {len(node.value)} characters at line {mark.line + 1}, column '
                f'{mark.column + 1} has more than the {digits} decimal digits Python reads',
            )
        return value


YamlLoader.add_constructor('tag:yaml.org,2002:int', YamlLoader.construct_yaml_int)


YamlLoader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$'),
    list('-+0123456789.'),
)


def check_regular_file(path: Path) -> None:
    """
    Raise ValueError unless ``path`` (symlinks followed) is a regular file.

    OSError (e.g. FileNotFoundError) is raised when it cannot be examined.
    """
    mode = path.stat().st_mode
    if stat.S_ISREG(mode):
        return
    kind = next((name for test, name in FILE_KINDS if test(mode)), 'not a file')
    target = os.path.realpath(path)
    behind = f', {target} behind a symlink' if Path(target) != path.absolute() else ''
    raise ValueError(f'not a regular file ({kind}{behind})')


def read_text(path: Path) -> str:
    """
    Return the UTF-8 text of the regular file ``path``, refusing one over :data:`MAX_TEXT_BYTES`.

    ValueError names what is wrong (not a regular file, too long, not UTF-8); OSError is
    raised when the file cannot be read.
    """
    check_regular_file(path)
    limit = MAX_TEXT_BYTES
    with path.open('rb') as stream:
        data = stream.read(limit + 1)
    if len(data) > limit:
        raise ValueError(f'longer than the {limit} bytes a text file may have')
    try:
        return data.decode('utf-8')
    except UnicodeDecodeError as error:
        raise ValueError(f'not UTF-8 text ({error.reason} at byte {error.start})') from None


def read_yaml(path: Path) -> object:
    """
    Return the YAML document of the file ``path`` (read by :func:`read_text`, :class:`YamlLoader`).

    ValueError names what is wrong; OSError is raised when the file cannot be read. A document
    with an alias (``*name``, merge keys ``<<: *name`` too) is refused before it is built: half
    a kilobyte of nested aliases is a billion values to every check and error message that
    walks them (a map's ``name`` took 2.5 GB and 40 s to refuse, a ``checkin_schedule`` more
    than a minute). The parser's events are read first and the document built afterwards, so
    the text is parsed twice (the composer of libyaml's loader cannot be hooked): about
    doubling the read of a large file of numbers, nothing a map file notices.
    """
    text = read_text(path)
    try:
        for event in yaml.parse(text, Loader=YamlLoader):
            if isinstance(event, yaml.AliasEvent):
                mark = event.start_mark
                raise ValueError(
                    f'YAML aliases are not accepted, got *{event.anchor} at line '
                    f'{mark.line + 1}, column {mark.column + 1}'
                )
        return yaml.load(text, Loader=YamlLoader)
    except yaml.YAMLError as error:
        raise ValueError(f'not valid YAML: {" ".join(str(error).split())}') from None


def read_npz_arrays(path: Path) -> Dict[str, np.ndarray]:
    """
    Return every array of the ``.npz`` archive at ``path`` (no pickled objects).

    It raises ValueError for a file that is not a regular file or not a readable archive, and
    for a member whose ``.npy`` header claims more data than the member holds or elements of
    no bytes (checked before anything is read), or more than the available memory; OSError if
    the file is unreadable.
    """
    check_regular_file(path)
    with path.open('rb') as stream:
        if not zipfile.is_zipfile(stream):
            raise ValueError('not a .npz archive (not a zip file)')
        stream.seek(0)
        try:
            with zipfile.ZipFile(stream) as archive:
                return _archive_arrays(archive)
        except (
            ValueError,
            EOFError,
            zipfile.BadZipFile,
            zlib.error,
            NotImplementedError,  # a compression method zipfile lacks
            RuntimeError,  # an encrypted member
        ) as error:
            raise ValueError(f'not a readable .npz archive ({error})') from None


def _archive_arrays(archive: zipfile.ZipFile) -> Dict[str, np.ndarray]:
    """Return the arrays of an open archive, checking each member's header before its data."""
    members = {info.filename.removesuffix(NPY_SUFFIX): info for info in archive.infolist()}
    sizes = {key: _npy_data_bytes(archive, info) for key, info in members.items()}
    not_arrays = sorted(key for key, size in sizes.items() if size is None)
    if not_arrays:
        raise ValueError(f'{", ".join(not_arrays)} not .npy arrays')
    check_memory(sum(sizes.values()), f'reading {len(members)} arrays')
    arrays = {}
    for key, info in members.items():
        with archive.open(info) as member:
            arrays[key] = np.lib.format.read_array(member, allow_pickle=False)
    return arrays


def _npy_data_bytes(archive: zipfile.ZipFile, info: zipfile.ZipInfo) -> Optional[int]:
    """
    Return the bytes of data the member's ``.npy`` header declares, None if it is no array.

    Raise ValueError when the header is unreadable, declares more than the member holds, or
    declares elements of no bytes (``|V0``), which would pass that check at any shape.
    """
    if not info.filename.endswith(NPY_SUFFIX):
        return None
    with archive.open(info) as member:
        if member.read(len(NPY_MAGIC)) != NPY_MAGIC:
            return None
        member.seek(0)
        version = np.lib.format.read_magic(member)
        if version not in ((1, 0), (2, 0)):
            raise ValueError(f'{info.filename}: unsupported .npy format version {version}')
        read_header = getattr(np.lib.format, f'read_array_header_{version[0]}_0')
        shape, _, dtype = read_header(member)
        header_bytes = member.tell()
    if dtype.hasobject:
        return 0  # read_array refuses pickled objects before reading them
    if dtype.itemsize == 0 and math.prod(shape) > 0:
        # Elements of no bytes (|V0, <U0) would pass the size check at any shape.
        raise ValueError(f'{info.filename} declares {shape} elements of 0 bytes ({dtype})')
    declared = math.prod(shape) * dtype.itemsize
    if declared > info.file_size - header_bytes:
        raise ValueError(
            f'{info.filename} declares {shape} {dtype} ({declared} bytes), but holds '
            f'{info.file_size - header_bytes} bytes of data'
        )
    return declared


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

    ``kinds`` holds numpy dtype kind codes (e.g. ``'iu'`` for integers); any other array
    raises ValueError naming ``key``.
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

    It can when it is a new path or a regular file, in a writable directory (a file is
    replaced by a rename or rewritten, so its own mode does not matter). Devices,
    directories and other special files are never replaced.
    """
    path = Path(path)
    check_not_special_file(path)
    directory = path.parent
    if not directory.is_dir():
        raise ValueError(f'cannot write {path}: its directory does not exist')
    if not os.access(directory, os.W_OK | os.X_OK):
        raise ValueError(f'cannot write {path}: its directory {directory} is not writable')


def check_output_not_input(path: PathLike, inputs: Iterable[PathLike]) -> None:
    """
    Raise ValueError when ``path`` is the same file as one of ``inputs``.

    Symlinks and hard links are followed (``os.path.samefile``): an output never replaces a
    file the command reads.
    """
    path = Path(path)
    if not path.exists():
        return
    for source in inputs:
        try:
            same = os.path.samefile(path, source)
        except OSError:  # an input that no longer exists
            continue
        if same:
            raise ValueError(f'cannot write {path}: it is the input file {source}')


def check_not_special_file(path: Path) -> None:
    """Raise ValueError when ``path`` exists and is not a regular file (a device, a directory)."""
    if path.exists() and not path.is_file():
        raise ValueError(f'cannot write {path}: not a regular file')

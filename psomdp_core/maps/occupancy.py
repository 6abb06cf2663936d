"""
Occupancy maps in the ROS standard format, and the planning cells they give.

A nav2 ``map_server`` map is a YAML file (``image``, ``resolution``, ``origin``, ``negate``,
``occupied_thresh``, ``free_thresh``, optional ``mode``; other keys are ignored, as
map_server ignores them) beside a PGM/PNG image, read here with Pillow. Pixels follow
map_server's ``loadMapFromFile`` (nav2_map_server/src/map_io.cpp):

* shade = mean of the red, green and blue channels in [0, 1] (a grey image has all three
  equal), with the alpha channel averaged in as a fourth channel in mode ``trinary`` when
  the image has one; occupancy p = 1 − shade, or shade with ``negate: 1``;
* ``trinary`` (the default): occupied (100) when p > occupied_thresh, free (0) when
  p < free_thresh, unknown (−1) otherwise;
* ``scale``: unknown when the pixel is not opaque, else occupied / free as in trinary, and
  in between ``rint(100·(p − free_thresh)/(occupied_thresh − free_thresh))``;
* ``raw``: the value ``round(255·shade)`` itself when it lies in 0..100 (no negate), else
  unknown.

A pixel is *free* when its p < free_thresh (trinary, scale), or its raw value is below
100·free_thresh (raw). A live ``nav_msgs/OccupancyGrid`` (values 0..100, −1 unknown, data row
0 at the bottom) has its free cells below 100·free_thresh: the file's free cells when
map_server publishes a trinary map (or a raw one, with its free_thresh), not a scale map,
whose published values are rescaled between the thresholds.

Planning cells are blocks of k × k pixels, k = cell_size / resolution a whole number,
starting at the image's top-left pixel; the grid has ⌈H/k⌉ × ⌈W/k⌉ cells, pixels past the
image's edge count as unknown, and a cell is free when every pixel in it is free
(:mod:`psomdp_core.maps.cell_geometry` places them in the map frame).

Sizes are checked before work: an image's pixel count (from its header, before it is
decoded; also Pillow's decompression-bomb limit) and a live grid's against the available
memory (:func:`psomdp_core.solvers.memory.check_memory`, :data:`PIXEL_BYTES` per pixel), a
block of k × k pixels against the map's size. Images are decoded a strip of rows at a time,
so the memory a map takes is a few bytes per pixel. Pixels of 32-bit grey images beyond
the 16-bit range map_server reads are refused.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import re
from typing import Mapping, Optional, Sequence, Tuple
import warnings

import numpy as np
from PIL import Image, UnidentifiedImageError
from psomdp_core.files.file_schema import check_regular_file, PathLike, read_yaml
from psomdp_core.maps.cell_geometry import CellGeometry, COORDINATE_LIMIT
from psomdp_core.solvers.memory import check_memory
from psomdp_core.validation import is_finite_real

NAV2_REQUIRED_KEYS = ('image', 'resolution', 'origin', 'negate', 'occupied_thresh', 'free_thresh')
MODES = ('trinary', 'scale', 'raw')
FREE, OCCUPIED, UNKNOWN = 0, 100, -1  # nav2_util/occ_grid_values.hpp
DEFAULT_FREE_THRESH = 0.25
SIXTEEN_BIT_GREY = ('I', 'I;16', 'I;16B', 'I;16L')  # 'I' holds 32 bits: checked to fit 16
SIXTEEN_BIT_FULL_SCALE = 65535
FLOATING_POINT_MODE = 'F'
"""Pillow's mode of 32-bit floating-point images (TIFF), refused from the header: converted as
colour, every shade in 0..1 was black, and the whole map occupied."""
DECIMAL_INTEGER = re.compile(r'[+-]?[0-9]+')
DECIMAL_NUMBER = re.compile(r'[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?')
"""The texts of numbers :func:`as_yaml_cpp_number` reads from a quoted scalar, as C++ streams
read them (no spaces around)."""
PIXEL_BYTES = 8
"""The bytes per pixel of reading a map: the decoded image (up to 4), its values and free
mask (2) and a margin; a strip of rows is converted at a time (:data:`STRIP_PIXELS`)."""
STRIP_PIXELS = 1 << 18
YAW_TOLERANCE = 1e-9  # radians
WHOLE_TOLERANCE = 1e-6  # relative: how far cell_size / resolution may be from a whole number
# (an OccupancyGrid carries its resolution as a float32: 0.05 arrives as 0.05000000074505806)


@dataclass(frozen=True, eq=False)
class OccupancyMap:
    """
    The pixels of an occupancy map, image row 0 at the top.

    ``values`` (H, W) int8 are the OccupancyGrid values map_server publishes for them,
    ``free`` (H, W) which pixels are free; ``resolution`` is metres per pixel and ``origin``
    the map-frame (x, y) of the image's lower-left corner. ``sources`` are the files it was
    read from (the map_server YAML and its image; none for a live grid).
    """

    values: np.ndarray
    free: np.ndarray
    resolution: float
    origin: Tuple[float, float]
    sources: Tuple[Path, ...] = ()

    def __post_init__(self) -> None:
        if self.values.ndim != 2 or self.values.shape != self.free.shape or not self.values.size:
            raise ValueError(
                f'an occupancy map needs equal non-empty (H, W) values and free masks, '
                f'got shapes {self.values.shape} and {self.free.shape}'
            )
        for array in (self.values, self.free):
            array.setflags(write=False)

    def planning_cells(self, cell_size: float) -> Tuple[np.ndarray, CellGeometry]:
        """
        Return the mask of the free planning cells of ``cell_size`` metres, and their geometry.

        The mask has shape (rows, cols). It raises ValueError when a cell is not a whole
        number of pixels, or is larger than the whole map.
        """
        height, width = self.free.shape
        k = pixels_per_cell(cell_size, self.resolution, max(height, width))
        rows, cols = -(-height // k), -(-width // k)
        # A block reaching past the image's edge holds unknown pixels: never free.
        free_cells = np.zeros((rows, cols), dtype=bool)
        whole_rows, whole_cols = height // k, width // k
        blocks = self.free[: whole_rows * k, : whole_cols * k]
        free_cells[:whole_rows, :whole_cols] = blocks.reshape(whole_rows, k, whole_cols, k).all(
            axis=(1, 3)
        )
        # cell_size / k is the resolution up to round-off (a float32 one from a message)
        return free_cells, CellGeometry(rows, cols, cell_size / k, k, height, self.origin)


def pixels_per_cell(cell_size: float, resolution: float, largest: int) -> int:
    """
    Return k = cell_size / resolution.

    Raise ValueError unless it is a whole number ≥ 1 and at most ``largest`` (the map's longer
    side in pixels: a cell is never larger than the whole map).
    """
    _check_positive(cell_size, 'cell_size')
    ratio = cell_size / resolution
    if ratio > largest:
        raise ValueError(
            f'cell_size {cell_size!r} m is {ratio:.6g} pixels of the map resolution '
            f"{resolution!r} m, more than the {largest} pixels of the map's longer side"
        )
    k = round(ratio)
    if k < 1 or abs(ratio - k) > WHOLE_TOLERANCE * ratio:
        raise ValueError(
            f'cell_size {cell_size!r} m must be a whole multiple of the map resolution '
            f'{resolution!r} m (cell_size / resolution = {ratio:.6g})'
        )
    return int(k)


def load_occupancy_map(path: PathLike) -> OccupancyMap:
    """
    Return the occupancy map of a nav2 map_server YAML file and its image.

    It raises ValueError naming the file and the bad key or value (also for a file that is
    not a regular file, an image too large for Pillow's decompression-bomb limit or one that
    cannot be decoded), MemoryRefusalError (a ValueError) for an image too large for the
    available memory, and OSError when a file cannot be read.
    """
    path = Path(path)
    try:
        return _map_from_document(read_yaml(path), path)
    except ValueError as error:
        raise ValueError(f'{path}: {error}') from None


def occupancy_grid_map(
    data: Sequence[int],
    width: int,
    height: int,
    resolution: float,
    origin: Sequence[float],
    free_thresh: float = DEFAULT_FREE_THRESH,
) -> OccupancyMap:
    """
    Return the occupancy map of an OccupancyGrid message's fields (data row 0 at the bottom).

    ``origin`` is (x, y, yaw); a cell is free when its value lies in [0, 100·free_thresh).
    ValueError names a bad size, value, resolution, origin or threshold, and
    MemoryRefusalError (a ValueError) a grid too large for the available memory (checked
    before it is converted).
    """
    _check_fraction(free_thresh, 'free_thresh')
    resolution, origin = _validated_resolution(resolution), _validated_origin(origin)
    if len(data) != width * height or not len(data):
        raise ValueError(
            f'occupancy grid data has {len(data)} values, expected {width} x {height}'
        )
    check_memory(PIXEL_BYTES * len(data), f'an occupancy grid of {width} x {height} cells')
    values = np.asarray(data, dtype=np.int16)
    bad = (values < UNKNOWN) | (values > OCCUPIED)
    if bad.any():
        index = int(np.argmax(bad))
        raise ValueError(
            f'occupancy grid value {values[index]} at index {index} is not in -1..100'
        )
    image = values.reshape(height, width)[::-1].astype(np.int8)
    free = (image >= 0) & (image < 100.0 * free_thresh)
    return OccupancyMap(image, free, resolution, origin)


def pixel_occupancy(
    image: Image.Image, mode: str, negate: bool, occupied_thresh: float, free_thresh: float
) -> Tuple[np.ndarray, np.ndarray]:
    """
    Return (values, free) of every pixel of ``image`` by map_server's rules for ``mode``.

    As map_server does, the channels are averaged as integers and then scaled to [0, 1], so
    a grey pixel of value v has shade exactly v / 255 (v / 65535 for 16-bit images). The image
    is converted a strip of rows at a time, a grey one through a table of its levels.
    Raises ValueError for a 32-bit grey pixel beyond 16 bits.
    """
    thresholds = (mode, negate, occupied_thresh, free_thresh)
    full_scale = _grey_full_scale(image)
    if full_scale is not None:  # every level once: the table holds each level's result
        levels = np.arange(full_scale + 1, dtype=np.float64)[:, None]
        level_values, level_free = _occupancy(levels, None, float(full_scale), *thresholds)
    width, height = image.size
    values, free = np.empty((height, width), dtype=np.int8), np.empty((height, width), dtype=bool)
    strip_rows = max(1, STRIP_PIXELS // max(width, 1))
    for top in range(0, height, strip_rows):
        bottom = min(top + strip_rows, height)
        strip = image.crop((0, top, width, bottom))
        if full_scale is None:
            channels = _colour_channels(strip)
            values[top:bottom], free[top:bottom] = _occupancy(*channels, *thresholds)
        else:
            grey = _grey_levels(strip, full_scale)
            values[top:bottom], free[top:bottom] = level_values[grey], level_free[grey]
    return values, free


def _grey_full_scale(image: Image.Image) -> Optional[int]:
    """Return the largest level of a grey image without alpha (255 or 65535), else None."""
    if 'transparency' in image.info:
        return None
    if image.mode in SIXTEEN_BIT_GREY:
        return SIXTEEN_BIT_FULL_SCALE
    if image.mode == 'L':
        return 255
    return None


def _grey_levels(strip: Image.Image, full_scale: int) -> np.ndarray:
    """Return the levels of a strip of a grey image; ValueError for one beyond ``full_scale``."""
    grey = np.asarray(strip)
    if grey.size and not 0 <= grey.min() <= grey.max() <= full_scale:
        beyond = int(grey.min() if grey.min() < 0 else grey.max())
        raise ValueError(
            f'a 32-bit grey pixel value {beyond} is beyond the 16-bit range '
            f'0..{full_scale} map_server reads'
        )
    return grey


def _colour_channels(strip: Image.Image) -> Tuple[np.ndarray, Optional[np.ndarray], float]:
    """
    Return (red, green, blue channels, alpha or None, full scale) of a colour image's strip.

    A 16-bit grey image with a transparent level (a PNG's tRNS chunk) keeps its 16 bits: its
    alpha is 0 at that level, else full (Pillow's conversion to RGBA would cut it to 8 bits).
    """
    if strip.mode in SIXTEEN_BIT_GREY:
        grey = _grey_levels(strip, SIXTEEN_BIT_FULL_SCALE).astype(np.float64)
        opaque = grey != strip.info['transparency']
        alpha = np.where(opaque, float(SIXTEEN_BIT_FULL_SCALE), 0.0)
        return np.repeat(grey[..., None], 3, axis=-1), alpha, float(SIXTEEN_BIT_FULL_SCALE)
    has_alpha = 'A' in strip.getbands() or 'transparency' in strip.info
    channels = np.asarray(strip.convert('RGBA' if has_alpha else 'RGB'), dtype=np.float64)
    if has_alpha:
        return channels[..., :3], channels[..., 3], 255.0
    return channels, None, 255.0


def _occupancy(
    channels: np.ndarray,
    alpha: Optional[np.ndarray],
    full_scale: float,
    mode: str,
    negate: bool,
    occupied_thresh: float,
    free_thresh: float,
) -> Tuple[np.ndarray, np.ndarray]:
    """Return (values, free) of pixels given as (..., channels) levels of ``full_scale``."""
    if mode == 'trinary' and alpha is not None:
        channels = np.concatenate([channels, alpha[..., None]], axis=-1)
    shade = channels.sum(axis=-1) / channels.shape[-1] / full_scale
    occupancy = shade if negate else 1.0 - shade
    if mode == 'raw':
        raw = np.floor(255.0 * shade + 0.5)  # C++ std::round: halves away from zero
        known = raw <= OCCUPIED
        values = np.where(known, raw, UNKNOWN)
        return values.astype(np.int8), known & (raw < 100.0 * free_thresh)
    occupied, free = occupancy > occupied_thresh, occupancy < free_thresh
    if mode == 'trinary':
        values = np.full(shade.shape, UNKNOWN)
    else:
        values = np.rint((occupancy - free_thresh) / (occupied_thresh - free_thresh) * 100.0)
    values = np.where(occupied, OCCUPIED, np.where(free, FREE, values))
    if mode == 'scale' and alpha is not None:
        opaque = alpha == full_scale
        values, free = np.where(opaque, values, UNKNOWN), free & opaque
    return values.astype(np.int8), free


def _map_from_document(document: object, path: Path) -> OccupancyMap:
    if not isinstance(document, Mapping):
        keys = ', '.join(NAV2_REQUIRED_KEYS)
        raise ValueError(f'a map_server map must be a mapping with keys {keys}')
    missing = [key for key in NAV2_REQUIRED_KEYS if key not in document]
    if missing:
        raise ValueError(f'missing key(s) in the map_server map: {", ".join(missing)}')
    mode = document.get('mode', 'trinary')
    if not isinstance(mode, str) or mode.lower() not in MODES:
        raise ValueError(f'unsupported mode {mode!r} (map_server modes: {", ".join(MODES)})')
    negate = as_yaml_cpp_number(document['negate'])
    if isinstance(negate, (bool, int)) or negate in (0, 1):
        negate = bool(negate)  # map_server negates for any integer but 0
    else:
        raise ValueError(f'negate must be an integer (0: no, any other: yes), got {negate!r}')
    occupied_thresh = as_yaml_cpp_number(document['occupied_thresh'])
    free_thresh = as_yaml_cpp_number(document['free_thresh'])
    _check_fraction(occupied_thresh, 'occupied_thresh')
    _check_fraction(free_thresh, 'free_thresh')
    if not free_thresh < occupied_thresh:
        raise ValueError(
            f'free_thresh {free_thresh!r} must be below occupied_thresh {occupied_thresh!r}'
        )
    resolution = _validated_resolution(as_yaml_cpp_number(document['resolution']))
    origin = document['origin']
    if isinstance(origin, list):
        origin = [as_yaml_cpp_number(value) for value in origin]
    origin = _validated_origin(origin)
    image_name = document['image']
    if not isinstance(image_name, str) or not image_name:
        raise ValueError(f'image must be a file name, got {image_name!r}')
    image_path = path.parent / image_name
    values, free = _read_image(image_path, mode.lower(), negate, occupied_thresh, free_thresh)
    return OccupancyMap(values, free, resolution, origin, sources=(path, image_path))


def as_yaml_cpp_number(value: object) -> object:
    """
    Return ``value`` as a number where yaml-cpp reads it as one: a quoted number is a number.

    map_server reads each key with yaml-cpp's ``as<double>()`` / ``as<int>()``, which convert
    a scalar by its text whether it is quoted or not (``resolution: "0.05"`` is 0.05). Only
    decimal texts are read here (an integer's stays an int); any other value is returned as
    it is, for the checks to name.
    """
    if isinstance(value, str):
        if DECIMAL_INTEGER.fullmatch(value):
            return int(value)
        if DECIMAL_NUMBER.fullmatch(value):
            return float(value)
    return value


def _read_image(
    path: Path, mode: str, negate: bool, occupied_thresh: float, free_thresh: float
) -> Tuple[np.ndarray, np.ndarray]:
    """
    Return (values, free) of the image file ``path``, its size checked before it is decoded.

    ValueError names the image and what is wrong; OSError is raised when it cannot be read.
    """
    try:
        check_regular_file(path)
    except ValueError as error:
        raise ValueError(f'image {str(path)!r}: {error}') from None
    try:
        with warnings.catch_warnings():
            # Pillow warns of images of more than Image.MAX_IMAGE_PIXELS (89 million pixels;
            # past twice that it raises): the size is checked against the memory just below.
            warnings.simplefilter('ignore', Image.DecompressionBombWarning)
            image = Image.open(path)  # reads the header only
        with image:
            if image.mode == FLOATING_POINT_MODE:
                raise ValueError(
                    'a 32-bit floating-point image (Pillow mode F) is not read: save the map '
                    'as an 8- or 16-bit grey image'
                )
            width, height = image.size
            check_memory(
                PIXEL_BYTES * width * height, f'image {str(path)!r} of {width} x {height} pixels'
            )
            return pixel_occupancy(image, mode, negate, occupied_thresh, free_thresh)
    except UnidentifiedImageError:
        raise ValueError(f'image {str(path)!r} is not an image Pillow can read') from None
    except Image.DecompressionBombError as error:
        raise ValueError(f'image {str(path)!r} is too large: {error}') from None
    except ValueError as error:
        raise ValueError(f'image {str(path)!r}: {error}') from None
    except (SyntaxError, OSError) as error:  # SyntaxError: Pillow's broken PNG chunk
        if isinstance(error, OSError) and error.filename is not None:
            raise
        # Pillow's decoding errors name no file: e.g. "image file is truncated"
        raise ValueError(f'image {str(path)!r} cannot be decoded: {error}') from None


def _validated_resolution(resolution: object) -> float:
    _check_positive(resolution, 'resolution')
    return float(resolution)


def _validated_origin(origin: object) -> Tuple[float, float]:
    """Return (x, y) of an origin [x, y, yaw]; raise ValueError unless it is finite with yaw 0."""
    if (
        isinstance(origin, (str, bytes))
        or not isinstance(origin, Sequence)
        or len(origin) != 3
        or not all(is_finite_real(value) for value in origin)
    ):
        raise ValueError(f'origin must be [x, y, yaw] of three finite numbers, got {origin!r}')
    far = [value for value in origin[:2] if abs(value) > COORDINATE_LIMIT]
    if far:
        raise ValueError(
            f'origin {far[0]!r} m is beyond the ±{COORDINATE_LIMIT:g} m a map may reach'
        )
    if abs(origin[2]) > YAW_TOLERANCE:
        raise ValueError(
            f'origin yaw must be 0 (rotated maps are not supported), got {origin[2]!r}'
        )
    return (float(origin[0]), float(origin[1]))


def _check_positive(value: object, what: str) -> None:
    if not (is_finite_real(value) and value > 0):
        raise ValueError(f'{what} must be a positive number, got {value!r}')


def _check_fraction(value: object, what: str) -> None:
    if not (is_finite_real(value) and 0.0 <= value <= 1.0):
        raise ValueError(f'{what} must be a number in [0, 1], got {value!r}')

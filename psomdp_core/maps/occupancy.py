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
0 at the bottom) has its free cells below 100·free_thresh.

Planning cells are blocks of k × k pixels, k = cell_size / resolution a whole number,
starting at the image's top-left pixel; the grid has ⌈H/k⌉ × ⌈W/k⌉ cells, pixels past the
image's edge count as unknown, and a cell is free when every pixel in it is free
(:mod:`psomdp_core.maps.cell_geometry` places them in the map frame).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import numbers
from pathlib import Path
from typing import Mapping, Sequence, Tuple

import numpy as np
from PIL import Image, UnidentifiedImageError
from psomdp_core.files.file_schema import PathLike
from psomdp_core.maps.cell_geometry import CellGeometry
import yaml

SAFE_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)
NAV2_REQUIRED_KEYS = ('image', 'resolution', 'origin', 'negate', 'occupied_thresh', 'free_thresh')
MODES = ('trinary', 'scale', 'raw')
FREE, OCCUPIED, UNKNOWN = 0, 100, -1  # nav2_util/occ_grid_values.hpp
DEFAULT_FREE_THRESH = 0.25
SIXTEEN_BIT_GREY = ('I', 'I;16', 'I;16B', 'I;16L')
YAW_TOLERANCE = 1e-9  # radians
WHOLE_TOLERANCE = 1e-6  # relative: how far cell_size / resolution may be from a whole number
# (an OccupancyGrid carries its resolution as a float32: 0.05 arrives as 0.05000000074505806)


@dataclass(frozen=True, eq=False)
class OccupancyMap:
    """
    The pixels of an occupancy map, image row 0 at the top.

    ``values`` (H, W) int8 are the OccupancyGrid values map_server publishes for them,
    ``free`` (H, W) which pixels are free; ``resolution`` is metres per pixel and ``origin``
    the map-frame (x, y) of the image's lower-left corner.
    """

    values: np.ndarray
    free: np.ndarray
    resolution: float
    origin: Tuple[float, float]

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

        The mask has shape (rows, cols).
        """
        k = pixels_per_cell(cell_size, self.resolution)
        height, width = self.free.shape
        rows, cols = -(-height // k), -(-width // k)
        padded = np.zeros((rows * k, cols * k), dtype=bool)  # past the edge: unknown, not free
        padded[:height, :width] = self.free
        free_cells = padded.reshape(rows, k, cols, k).all(axis=(1, 3))
        # cell_size / k is the resolution up to round-off (a float32 one from a message)
        return free_cells, CellGeometry(rows, cols, cell_size / k, k, height, self.origin)


def pixels_per_cell(cell_size: float, resolution: float) -> int:
    """Return k = cell_size / resolution, or raise ValueError unless it is a whole number ≥ 1."""
    _check_positive(cell_size, 'cell_size')
    ratio = cell_size / resolution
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

    ValueError naming the file and the bad key or value; OSError when a file cannot be read.
    """
    path = Path(path)
    try:
        document = yaml.load(path.read_text(encoding='utf-8'), Loader=SAFE_LOADER)
    except yaml.YAMLError as error:
        raise ValueError(f'{path}: not valid YAML: {" ".join(str(error).split())}') from None
    try:
        return _map_from_document(document, path.parent)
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
    ValueError names a bad size, value, resolution, origin or threshold.
    """
    _check_fraction(free_thresh, 'free_thresh')
    values = np.asarray(data, dtype=np.int64)
    if values.shape != (width * height,) or not values.size:
        raise ValueError(
            f'occupancy grid data has {values.size} values, expected {width} x {height}'
        )
    bad = (values < UNKNOWN) | (values > OCCUPIED)
    if bad.any():
        index = int(np.argmax(bad))
        raise ValueError(
            f'occupancy grid value {values[index]} at index {index} is not in -1..100'
        )
    image = values.reshape(height, width)[::-1].astype(np.int8)
    free = (image >= 0) & (image < 100.0 * free_thresh)
    return OccupancyMap(image, free, _validated_resolution(resolution), _validated_origin(origin))


def pixel_occupancy(
    image: Image.Image, mode: str, negate: bool, occupied_thresh: float, free_thresh: float
) -> Tuple[np.ndarray, np.ndarray]:
    """
    (values, free) of every pixel of ``image`` by map_server's rules for ``mode``.

    As map_server does, the channels are averaged as integers and then scaled to [0, 1], so
    a grey pixel of value v has shade exactly v / 255 (v / 65535 for 16-bit images).
    """
    if image.mode in SIXTEEN_BIT_GREY:
        grey = np.asarray(image, dtype=np.float64)
        channels, alpha, full_scale = np.stack([grey] * 3, axis=-1), None, 65535.0
    else:
        has_alpha = 'A' in image.getbands() or 'transparency' in image.info
        channels = np.asarray(image.convert('RGBA' if has_alpha else 'RGB'), dtype=np.float64)
        if has_alpha:
            channels, alpha = channels[..., :3], channels[..., 3]
        else:
            alpha = None
        full_scale = 255.0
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


def _map_from_document(document: object, directory: Path) -> OccupancyMap:
    if not isinstance(document, Mapping):
        keys = ', '.join(NAV2_REQUIRED_KEYS)
        raise ValueError(f'a map_server map must be a mapping with keys {keys}')
    missing = [key for key in NAV2_REQUIRED_KEYS if key not in document]
    if missing:
        raise ValueError(f'missing key(s) in the map_server map: {", ".join(missing)}')
    mode = document.get('mode', 'trinary')
    if not isinstance(mode, str) or mode.lower() not in MODES:
        raise ValueError(f'unsupported mode {mode!r} (map_server modes: {", ".join(MODES)})')
    negate = document['negate']
    if isinstance(negate, bool) or negate in (0, 1):
        negate = bool(negate)
    else:
        raise ValueError(f'negate must be 0 or 1, got {negate!r}')
    occupied_thresh, free_thresh = document['occupied_thresh'], document['free_thresh']
    _check_fraction(occupied_thresh, 'occupied_thresh')
    _check_fraction(free_thresh, 'free_thresh')
    if not free_thresh < occupied_thresh:
        raise ValueError(
            f'free_thresh {free_thresh!r} must be below occupied_thresh {occupied_thresh!r}'
        )
    resolution = _validated_resolution(document['resolution'])
    origin = _validated_origin(document['origin'])
    image_name = document['image']
    if not isinstance(image_name, str) or not image_name:
        raise ValueError(f'image must be a file name, got {image_name!r}')
    image_path = directory / image_name
    try:
        with Image.open(image_path) as image:
            values, free = pixel_occupancy(
                image, mode.lower(), negate, occupied_thresh, free_thresh
            )
    except UnidentifiedImageError:
        raise ValueError(f'image {str(image_path)!r} is not an image Pillow can read') from None
    return OccupancyMap(values, free, resolution, origin)


def _validated_resolution(resolution: object) -> float:
    _check_positive(resolution, 'resolution')
    return float(resolution)


def _validated_origin(origin: object) -> Tuple[float, float]:
    """(x, y) of an origin [x, y, yaw]; ValueError unless it has three finite numbers and yaw 0."""
    if (
        isinstance(origin, (str, bytes))
        or not isinstance(origin, Sequence)
        or len(origin) != 3
        or not all(_is_finite_number(value) for value in origin)
    ):
        raise ValueError(f'origin must be [x, y, yaw] of three finite numbers, got {origin!r}')
    if abs(origin[2]) > YAW_TOLERANCE:
        raise ValueError(
            f'origin yaw must be 0 (rotated maps are not supported), got {origin[2]!r}'
        )
    return (float(origin[0]), float(origin[1]))


def _check_positive(value: object, what: str) -> None:
    if not (_is_finite_number(value) and value > 0):
        raise ValueError(f'{what} must be a positive number, got {value!r}')


def _check_fraction(value: object, what: str) -> None:
    if not (_is_finite_number(value) and 0.0 <= value <= 1.0):
        raise ValueError(f'{what} must be a number in [0, 1], got {value!r}')


def _is_finite_number(value: object) -> bool:
    return not isinstance(value, bool) and isinstance(value, numbers.Real) and math.isfinite(value)

"""nav2 map_server occupancy maps: pixel rules of each mode, planning cells, files, live grids."""

from __future__ import annotations

from pathlib import Path
import warnings

import numpy as np
from PIL import Image
from psomdp_core.maps.occupancy import (
    FREE,
    load_occupancy_map,
    occupancy_grid_map,
    OCCUPIED,
    pixels_per_cell,
    UNKNOWN,
)
import pytest

NAV2_DEFAULTS = {
    'resolution': 0.1,
    'origin': [0.0, 0.0, 0.0],
    'negate': 0,
    'occupied_thresh': 0.65,
    'free_thresh': 0.25,
}


def write_map(
    directory: Path, pixels: np.ndarray, name: str = 'map.pgm', image_mode=None, **keys
) -> Path:
    """
    Return a map_server YAML beside an image of ``pixels`` (uint8).

    The YAML holds NAV2_DEFAULTS, overridden by ``keys``.
    """
    Image.fromarray(np.asarray(pixels, dtype=np.uint8), mode=image_mode).save(directory / name)
    document = {'image': name, **NAV2_DEFAULTS, **keys}
    lines = [f'{key}: {value}' for key, value in document.items()]
    path = directory / 'map.yaml'
    path.write_text('\n'.join(lines) + '\n', encoding='utf-8')
    return path


def grey_row(levels) -> np.ndarray:
    return np.array([levels], dtype=np.uint8)


def test_trinary_thresholds_at_and_around_the_boundaries(tmp_path):
    occupied_thresh, free_thresh = (255 - 89) / 255, (255 - 191) / 255  # p of grey 89 and 191
    levels = [88, 89, 90, 190, 191, 192, 0, 255, 150]
    occupancy = load_occupancy_map(
        write_map(
            tmp_path, grey_row(levels), occupied_thresh=occupied_thresh, free_thresh=free_thresh
        )
    )
    # p > occupied_thresh is occupied, p < free_thresh free, the thresholds themselves unknown.
    expected = [OCCUPIED, UNKNOWN, UNKNOWN, UNKNOWN, UNKNOWN, FREE, OCCUPIED, FREE, UNKNOWN]
    np.testing.assert_array_equal(occupancy.values[0], expected)
    np.testing.assert_array_equal(occupancy.free[0], np.array(expected) == FREE)


def test_negate_swaps_black_and_white(tmp_path):
    occupancy = load_occupancy_map(write_map(tmp_path, grey_row([0, 255, 128]), negate=1))
    np.testing.assert_array_equal(occupancy.values[0], [FREE, OCCUPIED, UNKNOWN])


def test_colour_is_averaged_to_grey(tmp_path):
    pixels = np.array([[[255, 0, 0], [255, 255, 0], [30, 250, 250], [0, 0, 90]]], dtype=np.uint8)
    occupancy = load_occupancy_map(write_map(tmp_path, pixels, name='map.png', image_mode='RGB'))
    # grey 85 (p 0.67), 170 (p 0.33), 176.7 (p 0.31), 30 (p 0.88)
    np.testing.assert_array_equal(occupancy.values[0], [OCCUPIED, UNKNOWN, UNKNOWN, OCCUPIED])
    free = load_occupancy_map(
        write_map(tmp_path, pixels, name='map.png', image_mode='RGB', free_thresh=0.32)
    )
    np.testing.assert_array_equal(free.values[0], [OCCUPIED, UNKNOWN, FREE, OCCUPIED])


def test_trinary_averages_alpha_in(tmp_path):
    pixels = np.array([[[255, 255, 255, 255], [255, 255, 255, 0], [0, 0, 0, 255]]], dtype=np.uint8)
    occupancy = load_occupancy_map(write_map(tmp_path, pixels, name='map.png', image_mode='RGBA'))
    # transparent white: shade (3·255 + 0)/4/255 = 0.75, p = 0.25, not below free_thresh 0.25
    np.testing.assert_array_equal(occupancy.values[0], [FREE, UNKNOWN, OCCUPIED])


def test_scale_mode_values_and_transparency(tmp_path):
    levels = [255, 0, 150, 178, 200]  # p = 0, 1, 105/255, 77/255, 55/255
    pixels = np.zeros((1, len(levels), 4), dtype=np.uint8)
    pixels[0, :, :3] = np.array(levels)[:, None]
    pixels[0, :, 3] = [255, 255, 255, 255, 128]
    occupancy = load_occupancy_map(
        write_map(tmp_path, pixels, name='map.png', image_mode='RGBA', mode='scale')
    )
    # in between: rint(100·(p − 0.25)/(0.65 − 0.25)): 40.4 → 40, 12.99 → 13; not opaque: −1
    np.testing.assert_array_equal(occupancy.values[0], [FREE, OCCUPIED, 40, 13, UNKNOWN])
    np.testing.assert_array_equal(occupancy.free[0], [True, False, False, False, False])


def test_raw_mode_takes_the_value_itself(tmp_path):
    levels = grey_row([0, 24, 25, 100, 101, 255])
    occupancy = load_occupancy_map(write_map(tmp_path, levels, mode='raw'))
    np.testing.assert_array_equal(occupancy.values[0], [0, 24, 25, 100, UNKNOWN, UNKNOWN])
    # free below 100·free_thresh = 25; raw ignores negate
    np.testing.assert_array_equal(occupancy.free[0], [True, True, False, False, False, False])
    negated = load_occupancy_map(write_map(tmp_path, grey_row([0, 24]), mode='raw', negate=1))
    np.testing.assert_array_equal(negated.values[0], [0, 24])


def test_mode_names_are_case_insensitive(tmp_path):
    occupancy = load_occupancy_map(write_map(tmp_path, grey_row([0, 255]), mode='Trinary'))
    np.testing.assert_array_equal(occupancy.values[0], [OCCUPIED, FREE])


def test_sixteen_bit_grey(tmp_path):
    pixels = np.array([[0, 65535, 30000]], dtype=np.uint16)
    Image.fromarray(pixels).save(tmp_path / 'deep.png')
    path = tmp_path / 'map.yaml'
    path.write_text(
        'image: deep.png\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\n'
        'occupied_thresh: 0.65\nfree_thresh: 0.25\n',
        encoding='utf-8',
    )
    np.testing.assert_array_equal(load_occupancy_map(path).values[0], [OCCUPIED, FREE, UNKNOWN])


@pytest.mark.parametrize(
    'mode, expected',
    [
        # trinary: alpha 0 averaged in, (3·60000 + 0)/4/65535 = 0.687, p = 0.313: unknown
        ('trinary', [UNKNOWN, FREE, OCCUPIED]),
        # scale: a pixel that is not opaque is unknown
        ('scale', [UNKNOWN, FREE, OCCUPIED]),
    ],
)
def test_sixteen_bit_grey_with_a_transparent_level(tmp_path, mode, expected):
    pixels = np.array([[60000, 60000, 100]], dtype=np.uint16)
    Image.fromarray(pixels).save(tmp_path / 'deep.png', transparency=60000)
    with Image.open(tmp_path / 'deep.png') as image:
        assert image.info['transparency'] == 60000  # a PNG tRNS chunk
    pixels[0, 1] = 59999  # opaque: p = 0.085, free
    Image.fromarray(pixels).save(tmp_path / 'deep.png', transparency=60000)
    path = tmp_path / 'map.yaml'
    path.write_text(
        f'image: deep.png\nmode: {mode}\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\n'
        'occupied_thresh: 0.65\nfree_thresh: 0.25\n',
        encoding='utf-8',
    )
    np.testing.assert_array_equal(load_occupancy_map(path).values[0], expected)


def test_planning_cells_are_free_only_when_every_pixel_is(tmp_path):
    pixels = np.full((25, 15), 255, dtype=np.uint8)  # 3 x 2 blocks of 10 x 10, the last partial
    pixels[3, 4] = 150  # one unknown pixel
    pixels[12, 13] = 0  # one occupied pixel
    occupancy = load_occupancy_map(write_map(tmp_path, pixels, resolution=0.05))
    free, geometry = occupancy.planning_cells(0.5)
    np.testing.assert_array_equal(free, [[False, False], [True, False], [False, False]])
    assert (geometry.num_rows, geometry.num_cols, geometry.pixels_per_cell) == (3, 2, 10)
    white = np.full((20, 20), 255, dtype=np.uint8)
    full = load_occupancy_map(write_map(tmp_path, white, resolution=0.05))
    assert full.planning_cells(0.5)[0].all()
    assert full.planning_cells(0.05)[0].shape == (20, 20)


@pytest.mark.parametrize(
    'cell_size, resolution, message',
    [
        (0.33, 0.1, r'cell_size 0.33 m must be a whole multiple of the map resolution 0.1 m'),
        (0.05, 0.1, r'cell_size / resolution = 0.5'),
        (0.0, 0.1, r'cell_size must be a positive number, got 0.0'),
    ],
)
def test_cell_size_must_be_whole_pixels(cell_size, resolution, message):
    with pytest.raises(ValueError, match=message):
        pixels_per_cell(cell_size, resolution, largest=100)


def test_whole_multiples_within_round_off():
    assert pixels_per_cell(0.5, 0.05, largest=100) == 10
    assert pixels_per_cell(0.3, 0.1, largest=100) == 3


@pytest.mark.parametrize(
    'keys, message',
    [
        ({'mode': 'fancy'}, r"unsupported mode 'fancy' \(map_server modes: trinary, scale, raw\)"),
        ({'origin': [0.0, 0.0, 0.5]}, r'origin yaw must be 0 .*got 0.5'),
        ({'origin': [0.0, 0.0]}, r'origin must be \[x, y, yaw\]'),
        ({'negate': 0.5}, r'negate must be an integer \(0: no, any other: yes\), got 0.5'),
        ({'negate': "'yes'"}, r"negate must be an integer .*, got 'yes'"),
        ({'resolution': "'0.1 m'"}, r"resolution must be a positive number, got '0.1 m'"),
        ({'free_thresh': 0.7}, r'free_thresh 0.7 must be below occupied_thresh 0.65'),
        ({'occupied_thresh': 1.5}, r'occupied_thresh must be a number in \[0, 1\], got 1.5'),
        ({'resolution': -0.1}, r'resolution must be a positive number, got -0.1'),
        ({'resolution': 10**400}, r'resolution must be a positive number, got 1000'),
        ({'free_thresh': 10**400}, r'free_thresh must be a number in \[0, 1\], got 1000'),
        ({'image': "''"}, r"image must be a file name, got ''"),
    ],
)
def test_bad_map_server_files_are_refused_by_name(tmp_path, keys, message):
    path = write_map(tmp_path, grey_row([255]), **keys)
    with pytest.raises(ValueError, match=message) as raised:
        load_occupancy_map(path)
    assert str(path) in str(raised.value)


def test_quoted_numbers_are_numbers_as_map_server_reads_them(tmp_path):
    levels = grey_row([0, 255, 128, 230])
    plain = load_occupancy_map(write_map(tmp_path, levels))
    quoted = {
        'resolution': '"0.1"',
        'origin': "['0', \"-0.0\", '0e0']",
        'occupied_thresh': "'.65'",
        'free_thresh': "'+25E-2'",
        'negate': "'0'",
    }
    same = load_occupancy_map(write_map(tmp_path, levels, **quoted))
    np.testing.assert_array_equal(same.values, plain.values)
    assert (same.resolution, same.origin) == (plain.resolution, plain.origin)


@pytest.mark.parametrize('negate', [1, 2, -1, "'1'", "'7'", 'true'])
def test_any_integer_but_0_negates_as_map_server_reads_it(tmp_path, negate):
    occupancy = load_occupancy_map(write_map(tmp_path, grey_row([0, 255]), negate=negate))
    np.testing.assert_array_equal(occupancy.values[0], [FREE, OCCUPIED])


def test_missing_keys_and_unreadable_images(tmp_path):
    path = tmp_path / 'map.yaml'
    path.write_text('image: map.pgm\nresolution: 0.1\n', encoding='utf-8')
    missing = 'missing key.*: origin, negate, occupied_thresh, free_thresh'
    with pytest.raises(ValueError, match=missing):
        load_occupancy_map(path)
    path = write_map(tmp_path, grey_row([255]))
    (tmp_path / 'map.pgm').write_text('not an image', encoding='utf-8')
    with pytest.raises(ValueError, match='is not an image Pillow can read'):
        load_occupancy_map(path)
    (tmp_path / 'map.pgm').unlink()
    with pytest.raises(FileNotFoundError):
        load_occupancy_map(path)


def test_occupancy_grid_message_rows_start_at_the_bottom():
    data = [0, 24, 25, -1, 100, 0]  # bottom row first: (0, 24, 25), top row (-1, 100, 0)
    occupancy = occupancy_grid_map(data, width=3, height=2, resolution=0.5, origin=(1.0, 2.0, 0.0))
    np.testing.assert_array_equal(occupancy.values, [[-1, 100, 0], [0, 24, 25]])
    np.testing.assert_array_equal(occupancy.free, [[False, False, True], [True, True, False]])
    assert occupancy.origin == (1.0, 2.0)
    strict = occupancy_grid_map(data, 3, 2, 0.5, (1.0, 2.0, 0.0), free_thresh=0.1)
    np.testing.assert_array_equal(strict.free, [[False, False, True], [True, False, False]])


@pytest.mark.parametrize(
    'arguments, message',
    [
        (([0, 0, 0], 2, 2, 0.5, (0, 0, 0)), r'3 values, expected 2 x 2'),
        (([0, 101], 2, 1, 0.5, (0, 0, 0)), r'value 101 at index 1 is not in -1..100'),
        (([0, 0], 2, 1, 0.5, (0, 0, 0.1)), r'origin yaw must be 0'),
        (([0, 0], 2, 1, 0.0, (0, 0, 0)), r'resolution must be a positive number'),
    ],
)
def test_bad_occupancy_grids_are_refused(arguments, message):
    with pytest.raises(ValueError, match=message):
        occupancy_grid_map(*arguments)


def test_float32_resolution_of_a_message_is_whole_pixels():
    resolution = float(np.float32(0.05))  # as an OccupancyGrid carries it
    occupancy = occupancy_grid_map([0] * 400, 20, 20, resolution, (0.0, 0.0, 0.0))
    free, geometry = occupancy.planning_cells(0.5)
    assert free.shape == (2, 2) and geometry.pixels_per_cell == 10
    assert geometry.cell_size == 0.5 and geometry.resolution == 0.05


def test_map_server_numbers_without_a_dot_are_numbers(tmp_path):
    """yaml-cpp reads 5e-2 and 1e-12 as numbers; PyYAML's YAML 1.1 would read strings."""
    path = write_map(tmp_path, grey_row([255, 0]), resolution='5e-2', origin='[0.0, 0.0, 1e-12]')
    occupancy = load_occupancy_map(path)
    assert occupancy.resolution == 0.05
    np.testing.assert_array_equal(occupancy.values[0], [FREE, OCCUPIED])


def test_the_image_and_yaml_are_the_maps_sources(tmp_path):
    path = write_map(tmp_path, grey_row([255]))
    assert load_occupancy_map(path).sources == (path, tmp_path / 'map.pgm')


def test_a_32_bit_pixel_beyond_16_bits_is_refused(tmp_path):
    pixels = np.array([[0, 65535, 70000]], dtype=np.int32)
    Image.fromarray(pixels, mode='I').save(tmp_path / 'map.tif')
    path = write_map(tmp_path, grey_row([255]))
    path.write_text(path.read_text().replace('map.pgm', 'map.tif'), encoding='utf-8')
    with pytest.raises(ValueError, match=r'map\.tif.*32-bit grey pixel value 70000 is beyond the '
                       r'16-bit range 0\.\.65535'):
        load_occupancy_map(path)


def test_a_floating_point_image_is_refused_from_its_header(tmp_path):
    Image.fromarray(np.array([[0.0, 1.0]], dtype=np.float32), mode='F').save(tmp_path / 'map.tif')
    path = write_map(tmp_path, grey_row([255]))
    path.write_text(path.read_text().replace('map.pgm', 'map.tif'), encoding='utf-8')
    with pytest.raises(ValueError, match=r"image '.*map\.tif': a 32-bit floating-point image "
                       r'\(Pillow mode F\) is not read'):
        load_occupancy_map(path)


def test_a_truncated_image_names_the_image(tmp_path):
    path = write_map(tmp_path, np.full((20, 20), 255))
    image = tmp_path / 'map.pgm'
    image.write_bytes(image.read_bytes()[:-100])
    with pytest.raises(ValueError, match=r"image '.*map\.pgm' cannot be decoded: .*truncated"):
        load_occupancy_map(path)


def test_a_png_with_a_broken_chunk_names_the_image(tmp_path):
    """Pillow raises SyntaxError for a chunk it cannot parse (here: IDAT's length zeroed)."""
    path = write_map(tmp_path, np.full((8, 10), 255), name='map.png')
    image = tmp_path / 'map.png'
    data = bytearray(image.read_bytes())
    length = data.index(b'IDAT') - 4
    data[length: length + 4] = bytes(4)
    image.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=r"image '.*map\.png' cannot be decoded: broken PNG"):
        load_occupancy_map(path)


def test_a_non_utf8_map_server_file_is_named(tmp_path):
    path = write_map(tmp_path, grey_row([255]))
    path.write_bytes(b'image: m\xe4p.pgm\n' + path.read_bytes())
    with pytest.raises(ValueError, match=rf'^{path}: not UTF-8 text'):
        load_occupancy_map(path)


def test_an_image_that_is_a_device_is_never_read(tmp_path):
    path = write_map(tmp_path, grey_row([255]))
    (tmp_path / 'map.pgm').unlink()
    (tmp_path / 'map.pgm').symlink_to('/dev/zero')
    with pytest.raises(ValueError, match=r'not a regular file \(a character device, /dev/zero'):
        load_occupancy_map(path)


def test_a_decompression_bomb_is_refused_from_its_header(tmp_path):
    """A 20000 × 20000 PGM as its header only: refused before any pixel is read."""
    path = write_map(tmp_path, grey_row([255]))
    (tmp_path / 'map.pgm').write_bytes(b'P5\n20000 20000\n255\n')
    with pytest.raises(ValueError, match=r'too large: .*400000000 pixels.*exceeds limit'):
        load_occupancy_map(path)


@pytest.mark.parametrize('resolution', [5e-7, 1e-300])
def test_a_cell_larger_than_the_map_is_refused_without_allocating(resolution):
    """Cells of 10^6 (or 5·10^299) pixels on a 1000 × 1000 grid: no padded copy is made."""
    occupancy = occupancy_grid_map(
        np.zeros(10**6, dtype=np.int8), 1000, 1000, resolution, (0.0, 0.0, 0.0)
    )
    with pytest.raises(ValueError, match=r'cell_size 0.5 m is .* pixels of the map resolution '
                       rf"{resolution!r} m, more than the 1000 pixels of the map's longer side"):
        occupancy.planning_cells(0.5)


def test_cells_past_the_edge_are_obstacles_without_a_padded_copy():
    occupancy = occupancy_grid_map([0] * 15, 5, 3, 1.0, (0.0, 0.0, 0.0))
    free, geometry = occupancy.planning_cells(2.0)
    np.testing.assert_array_equal(free, [[True, True, False], [False, False, False]])
    assert geometry.shape == (2, 3)


@pytest.mark.parametrize(
    'origin, message',
    [
        ((1e308, 0.0, 0.0), r'origin 1e\+308 m is beyond the ±1e\+09 m a map may reach'),
        ((0.0, float('nan'), 0.0), r'origin must be \[x, y, yaw\] of three finite numbers'),
    ],
)
def test_an_origin_out_of_range_is_refused(origin, message):
    with pytest.raises(ValueError, match=message):
        occupancy_grid_map([0, 0], 2, 1, 0.5, origin)


def test_an_image_past_pillows_bomb_warning_is_read_without_it(tmp_path, monkeypatch):
    monkeypatch.setattr(Image, 'MAX_IMAGE_PIXELS', 100)  # warns past 100 pixels, raises past 200
    path = write_map(tmp_path, np.full((10, 15), 255, dtype=np.uint8))
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        assert load_occupancy_map(path).free.all()

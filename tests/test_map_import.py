"""Map images to map files: colour classification, label removal, resolution, errors, CLI,
and agreement with the shipped harbour grids (when their source images are at hand)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from uwloc.cli import main
from uwloc.errors import UwlocError
from uwloc.sim.map_import import (
    ImportOptions,
    detect_water_colour,
    downsample,
    grid_shape,
    image_to_map,
    parse_colour,
    read_image,
    remove_labels,
    water_mask,
)
from uwloc.sim.maps import load_map, parse_map

WATER = (133, 213, 235)
LAND = (205, 247, 222)
TEXT = (12, 123, 142)  # dark teal label text, as on the Chesapeake screenshot
SHARED_MAPS = Path(__file__).resolve().parents[2] / "shared" / "maps"


def harbour() -> np.ndarray:
    """60 x 90 px: land with a 24 px channel (rows 18-41) whose label blocks it at 6 px cells."""
    img = np.empty((60, 90, 3), dtype=np.uint8)
    img[:] = LAND
    img[18:42] = WATER
    img[17] = img[42] = (151, 221, 231)  # anti-aliased shore, within tolerance 30 of water
    img[20:40, 40:44] = TEXT  # label in the water: enclosed, 80 px
    img[24:36, 66:78] = LAND  # island, 144 px: exactly cells (4-5, 11-12) at 6 px
    img[16:20, 10:14] = TEXT  # label on the shore: touches land
    img[36:40, 87:90] = TEXT  # speck at the image edge
    img[2:5, 50:80] = (40, 60, 200)  # a blue road on land: bluish but a minority
    return img


def opts(**kw) -> ImportOptions:
    base = {"water": WATER, "label_px": 100, "cell_px": 6, "min_water": 1.0}
    return ImportOptions(**(base | kw))


def test_colour_syntax():
    assert parse_colour("133, 213,235") == WATER
    assert parse_colour("#85d5eb") == WATER
    for bad in ("133,213", "1,2,3,4", "a,b,c", "256,0,0", "-1,0,0", "#85d5e", ""):
        with pytest.raises(UwlocError, match="bad colour"):
            parse_colour(bad)


def test_detect_water_colour_picks_dominant_bluish_exactly():
    assert detect_water_colour(harbour()) == WATER
    grey = np.full((10, 10, 3), 200, dtype=np.uint8)
    with pytest.raises(UwlocError, match="no bluish water"):
        detect_water_colour(grey, "grey.png")


def test_water_mask_tolerance():
    img = harbour()
    assert water_mask(img, WATER, 30)[42].all()  # anti-aliased shore counts at 30 ...
    assert not water_mask(img, WATER, 10)[42].any()  # ... not at 10
    assert not water_mask(img, WATER, 30)[0].any()  # land never


def test_remove_labels_fills_only_small_enclosed_specks():
    water = water_mask(harbour(), WATER, 30)
    cleaned, n, px = remove_labels(water, 100)
    assert cleaned[20:40, 40:44].all()  # label in the water: gone
    assert (n, px) == (1, 80)
    assert not cleaned[24:36, 66:78].any()  # island above the size threshold stays
    assert not cleaned[18:20, 10:14].any()  # label touching the shore stays land
    assert not cleaned[36:40, 87:90].any()  # speck at the image edge stays
    assert remove_labels(water, 200)[0][24:36, 66:78].all()  # a bigger threshold takes islands
    assert remove_labels(water, 0)[0] is water


def test_downsample_fraction_and_cell_edges():
    water = np.zeros((4, 6), dtype=bool)
    water[:, :3] = True
    water[0, 3] = True  # cell (0, 1) is 1/6 water
    assert downsample(water, 2, 2, 1.0).tolist() == [[True, False], [True, False]]
    assert downsample(water, 2, 2, 0.2).tolist() == [[True, False], [True, False]]
    assert downsample(water, 2, 2, 0.16).tolist() == [[True, True], [True, False]]
    # 7 px into 3 cells: edges at 0, 2, 4 -> widths 2, 2, 3; no pixel lost
    seven = np.zeros((1, 7), dtype=bool)
    seven[0, 6] = True
    assert downsample(seven, 1, 3, 0.3).tolist() == [[False, False, True]]


def test_grid_shape_resolutions():
    assert grid_shape(1097, 1671, ImportOptions(cols=80, rows=60)) == (60, 80, 1097, 1671)
    assert grid_shape(1097, 1671, ImportOptions(cols=80, rows=60, crop=True)) == (
        60, 80, 1080, 1600)
    assert grid_shape(60, 90, ImportOptions(cols=30)) == (20, 30, 60, 90)  # aspect kept
    assert grid_shape(60, 90, ImportOptions(rows=10)) == (10, 15, 60, 90)
    assert grid_shape(61, 95, ImportOptions(cell_px=6)) == (10, 15, 60, 90)


def test_label_removal_reconnects_the_channel():
    kept = image_to_map(harbour(), opts(label_px=0)).map
    removed = image_to_map(harbour(), opts()).map
    assert kept.shape == removed.shape == (10, 15)
    assert len(np.unique(kept.components())) - 1 == 2  # the label cuts the channel in two
    assert len(np.unique(removed.components())) - 1 == 1
    assert removed.water.sum() > kept.water.sum()
    # the channel's 4 x 15 cells, less the island (2 x 2), the edge speck (1) and the shore
    # label (2): those stay rock
    assert removed.water[3:7].sum() == 4 * 15 - 4 - 1 - 2
    assert not removed.water[[0, 1, 2, 7, 8, 9]].any()


def test_border_header_and_round_trip(tmp_path):
    result = image_to_map(harbour(), opts(border=True, name="bay", cell_size=4.5,
                                          cruise_depth=-3, seabed_depth=-9, rock_seed=7))
    gmap = result.map
    lines = [line for line in result.text.splitlines() if not line.startswith(";")]
    assert lines[0] == lines[-1] == "W" * 15
    assert all(line[0] == line[-1] == "W" for line in lines)
    assert "W" not in "".join(line[1:-1] for line in lines[1:-1])
    assert (gmap.name, gmap.cell_size, gmap.cruise_depth, gmap.seabed_depth, gmap.rock_seed) == (
        "bay", 4.5, -3.0, -9.0, 7)
    again = parse_map(result.text, source="again")
    assert np.array_equal(again.rock, gmap.rock) and again.text == gmap.text
    assert result.water_colour == WATER and result.labels_removed == 1


def test_auto_colour_from_file(tmp_path):
    from PIL import Image

    path = tmp_path / "bay.png"
    Image.fromarray(harbour()).save(path)
    result = image_to_map(path, opts(water=None))
    assert result.water_colour == WATER
    assert np.array_equal(result.map.rock, image_to_map(harbour(), opts()).map.rock)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"cols": 0}, "cols must be a positive"),
        ({"cell_px": -3}, "cell_px must be a positive"),
        ({"rows": 0, "cols": 5}, "rows must be a positive"),
        ({"cols": 5, "cell_px": 4}, "not both"),
        ({}, "choose a resolution"),
        ({"cols": 5, "min_water": 0}, "min_water"),
        ({"cols": 5, "tolerance": -1}, "tolerance"),
        ({"cols": 5, "label_px": -1}, "label size"),
        ({"cols": 5, "water": (1, 2, 300)}, "bad colour"),
    ],
)
def test_bad_options(kw, match):
    with pytest.raises(UwlocError, match=match):
        ImportOptions(**kw)


def test_bad_inputs(tmp_path):
    with pytest.raises(UwlocError, match=r"image not found: .*nope\.png"):
        read_image(tmp_path / "nope.png")
    fake = tmp_path / "fake.png"
    fake.write_text("not a picture")
    with pytest.raises(UwlocError, match=r"fake\.png: not an image"):
        read_image(fake)
    with pytest.raises(UwlocError, match="no water found"):
        image_to_map(harbour(), opts(water=(255, 0, 0)))
    with pytest.raises(UwlocError, match="do not fit"):
        image_to_map(harbour(), opts(cell_px=100))
    with pytest.raises(UwlocError, match="at least one pixel per cell"):
        image_to_map(harbour(), ImportOptions(water=WATER, cols=91, rows=10))
    with pytest.raises(UwlocError, match="no water cells"):
        image_to_map(harbour(), opts(cell_px=30, border=True))


def test_cli_import_show_list(tmp_path, capsys):
    from PIL import Image

    png = tmp_path / "bay.png"
    Image.fromarray(harbour()).save(png)
    out = tmp_path / "bay.txt"
    rc = main(["maps", "import", str(png), "--out", str(out), "--cell-px", "6",
               "--label-px", "100", "--min-water", "1", "--border", "--cell-size", "5"])
    assert rc == 0
    gmap = load_map(out)
    assert gmap.name == "bay" and gmap.shape == (10, 15) and gmap.cell_size == 5.0
    assert "labels removed: 1" in capsys.readouterr().out

    assert main(["maps", "show", str(out)]) == 0
    shown = capsys.readouterr().out
    assert "15 x 10 cells = 75 m x 50 m" in shown
    assert f"water      {int(gmap.water.sum())} cells" in shown
    assert "1 water body; largest" in shown and "drawn per episode" in shown
    assert gmap.text.splitlines()[3] in shown  # the preview

    assert main(["maps", "list"]) == 0
    assert "train" in capsys.readouterr().out

    assert main(["maps", "import", str(tmp_path / "x.png"), "--out", str(out),
                 "--cols", "5"]) == 2
    assert "image not found" in capsys.readouterr().err
    assert main(["maps", "import", str(png), "--out", str(out), "--cols", "5",
                 "--water", "blue"]) == 2
    assert "bad colour 'blue'" in capsys.readouterr().err


def test_show_shrinks_wide_maps(capsys):
    rows, cols = load_map("train").shape
    width = cols // 2
    assert main(["maps", "show", "train", "--width", str(width)]) == 0
    shown = capsys.readouterr().out
    assert "(1 character = 2x2 cells)" in shown
    preview = shown.split("cells)\n", 1)[1].splitlines()
    assert len(preview) == -(-rows // 2) and {len(line) for line in preview} == {width}


def _shipped(name: str):
    png, txt = SHARED_MAPS / f"{name}.png", SHARED_MAPS / f"{name}_80x60.txt"
    if not (png.exists() and txt.exists()):
        pytest.skip(f"reference harbour {png} not available")
    return png, load_map(txt)


SHIPPED = {"cols": 80, "rows": 60, "crop": True, "min_water": 1.0, "border": True}


def test_chesapeake_matches_shipped_grid_with_labels_removed():
    png, ref = _shipped("chesapeake")
    kept = image_to_map(png, ImportOptions(label_px=0, **SHIPPED)).map
    ours = image_to_map(png, ImportOptions(**SHIPPED))  # auto colour, default labels
    gmap = ours.map
    assert ours.water_colour == (133, 213, 235)
    assert (gmap.rock == ref.rock).mean() >= 0.99
    assert gmap.water.sum() >= ref.water.sum()
    # the labels cut the river: without removal its largest body is far smaller
    assert kept.main_component().sum() < 0.9 * ref.main_component().sum()
    assert gmap.main_component().sum() >= ref.main_component().sum()
    # the reference's main body, where we call it water, lies in one body of ours
    assert np.all(gmap.main_component()[ref.main_component() & gmap.water])


def test_st_thomas_matches_shipped_grid():
    png, ref = _shipped("st_thomas")
    exact = image_to_map(png, ImportOptions(water=(147, 183, 253), tolerance=0, label_px=0,
                                            **SHIPPED)).map
    assert np.array_equal(exact.rock, ref.rock)
    default = image_to_map(png, ImportOptions(**SHIPPED)).map
    assert (default.rock == ref.rock).mean() >= 0.99


def _big_chart(path: Path, width: int, height: int) -> Path:
    """A flat-colour chart: land with a channel and an island on whole 1/20ths of the image."""
    from PIL import Image

    img = np.empty((height, width, 3), dtype=np.uint8)
    img[:] = LAND
    img[height * 5 // 20: height * 14 // 20] = WATER
    img[height * 8 // 20: height * 10 // 20, width * 6 // 20: width * 9 // 20] = LAND
    Image.fromarray(img).save(path)
    return path


def test_a_large_image_is_read_at_the_resolution_of_the_grid(tmp_path, monkeypatch):
    from uwloc.sim import map_import

    png = _big_chart(tmp_path / "big.png", 1600, 1200)
    full = image_to_map(read_image(png), ImportOptions(cols=20, label_px=0)).map
    seen = []
    real = map_import.water_mask
    monkeypatch.setattr(map_import, "water_mask",
                        lambda rgb, *a: seen.append(rgb.shape) or real(rgb, *a))
    reduced = image_to_map(png, ImportOptions(cols=20, label_px=0)).map
    assert seen == [(15 * map_import.LOAD_CELL_PX, 20 * map_import.LOAD_CELL_PX, 3)]
    assert reduced.shape == full.shape == (15, 20)
    assert np.array_equal(reduced.rock, full.rock)


def test_an_image_beyond_pils_bomb_limit_imports_and_beyond_ours_is_one_line(
        tmp_path, monkeypatch, capsys):
    from PIL import Image

    from uwloc.sim import map_import

    png = _big_chart(tmp_path / "huge.png", 400, 300)
    monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", 10_000)  # the image is a "bomb" to PIL
    out = tmp_path / "huge.txt"
    assert main(["maps", "import", str(png), "--cols", "20", "--out", str(out)]) == 0
    assert load_map(out).shape == (15, 20)
    assert Image.MAX_IMAGE_PIXELS == 10_000  # PIL's own limit is left as it was
    monkeypatch.setattr(map_import, "MAX_IMAGE_PIXELS", 10_000)
    capsys.readouterr()
    assert main(["maps", "import", str(png), "--cols", "20", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert "crop or scale" in err

"""Thermal and tactile sensor models on synthetic inputs."""

import numpy as np
import pytest

from selvla.core.errors import InvalidValueError
from selvla.sim import make_env, robot
from selvla.sim.tactile import TactileConfig, TactileSensor, centred_on_contact
from selvla.sim.thermal import AMBIENT_C, ThermalConfig, ThermalSensor, colormap_lut


def test_thermal_maps_hot_geoms_to_brighter_colours():
    sensor = ThermalSensor(ThermalConfig(noise_c=0.0))
    segmentation = np.zeros((16, 16, 2), dtype=np.int32)
    segmentation[..., 1] = 5  # mjOBJ_GEOM
    segmentation[:, 8:, 0] = 1  # right half: geom 1
    segmentation[0, 0] = (-1, -1)  # background pixel
    image = sensor.image(segmentation, np.array([AMBIENT_C, 65.0]), np.random.default_rng(0))
    assert image.shape == (16, 16, 3) and image.dtype == np.uint8
    assert image[:, 12:].astype(int).sum() > image[:, :4].astype(int).sum() + 1000
    lut = colormap_lut()
    assert lut.shape == (256, 3) and lut[0].sum() < lut[-1].sum()


def test_sensor_configs_reject_bad_values():
    with pytest.raises(InvalidValueError, match="window"):
        ThermalConfig(window_c=(50.0, 20.0))
    with pytest.raises(InvalidValueError, match="gel_mm"):
        TactileConfig(gel_mm=0.0)


def _cylinder_depth(radius: float, size: int = 64, offset: float = 0.0) -> np.ndarray:
    """Depth seen by the pad camera of a cylinder of `radius` pressed onto the pad, `offset` (m)
    along the finger from the pad's middle."""
    field = robot.TACTILE_FIELD
    v = (np.arange(size) + 0.5) / size * field - field / 2 - offset
    gap = np.where(np.abs(v) < radius, radius - np.sqrt(np.clip(radius**2 - v**2, 0, None)), 1.0)
    return np.repeat((robot.TACTILE_BACKOFF + gap)[:, None], size, axis=1).astype(np.float32)


def test_tactile_imprint_width_tracks_the_wire_diameter():
    sensor = TactileSensor(TactileConfig(noise=0.0))
    thin = sensor.indentation(_cylinder_depth(0.0010))
    thick = sensor.indentation(_cylinder_depth(0.0012))
    width = lambda press: int((press[:, 0] > 0).sum())  # noqa: E731
    assert width(thick) >= width(thin) + 2  # 0.4 mm at 0.19 mm per pixel
    rng = np.random.default_rng(0)
    untouched = sensor.untouched(64, 64, rng)
    pressed = sensor.image(_cylinder_depth(0.0012), rng)
    assert np.abs(pressed.astype(int) - untouched.astype(int)).max() > 40


def test_a_contact_is_moved_to_the_middle_row_and_keeps_its_shape():
    press = np.zeros((64, 8), dtype=np.float32)
    press[5:13] = np.linspace(0.2, 1.0, 8)[:, None]
    for band in (press, press[::-1]):  # above and below the middle
        centred = centred_on_contact(band)
        rows = np.flatnonzero(centred.any(axis=1))
        weights = centred.sum(axis=1)
        assert abs(np.arange(64) @ weights / weights.sum() - 31.5) <= 0.5
        assert np.array_equal(centred[rows], band[band.any(axis=1)])
    untouched = np.zeros((64, 8), dtype=np.float32)
    assert np.array_equal(centred_on_contact(untouched), untouched)


def test_the_tactile_image_of_a_wire_is_the_same_wherever_the_jaw_holds_it():
    rng = np.random.default_rng(0)
    images = {
        centre: [
            TactileSensor(TactileConfig(noise=0.0, centre_contact=centre)).image(
                _cylinder_depth(0.0010, offset=offset), rng
            )
            for offset in (-0.003, 0.0, 0.003)
        ]
        for centre in (True, False)
    }
    low, middle, high = images[True]
    assert np.array_equal(low, middle) and np.array_equal(high, middle)
    low, middle, high = images[False]
    assert not np.array_equal(low, middle) and not np.array_equal(high, middle)


def test_tactile_lights_up_only_when_grasping():
    env = make_env("wire_selection", image_size=32, views=("tactile",))
    observation, _ = env.reset(seed=0)
    resting = observation["pixels"]["tactile"].astype(int)
    assert not env.unwrapped.tactile_indentation().any()
    while env.expert.phase != "lifting":
        observation, *_ = env.step(env.expert_action())
    held = observation["pixels"]["tactile"].astype(int)
    assert np.abs(held - resting).max() > 40
    # The indentation, centred on the contact, is the field that image shades: the wire's band,
    # across the whole gel.
    pressed_rows = centred_on_contact(env.unwrapped.tactile_indentation()).max(axis=1) > 0
    assert 0 < pressed_rows.sum() < 32
    changed_rows = np.abs(held - resting).max(axis=(1, 2)) > 40
    assert changed_rows[pressed_rows].mean() > changed_rows[~pressed_rows].mean()
    env.close()


def test_rgb_imperfections_are_seeded_and_validated():
    from selvla.sim.rgb import RGBConfig

    with pytest.raises(InvalidValueError, match="noise"):
        RGBConfig(noise=-1.0)
    clean = make_env("battery_sorting", image_size=32, views=("wrist",), rgb=RGBConfig(0, 0, 0, 0))
    real = make_env("battery_sorting", image_size=32, views=("wrist",))
    ideal = clean.reset(seed=4)[0]["pixels"]["wrist"]
    first = real.reset(seed=4)[0]["pixels"]["wrist"]
    again = real.reset(seed=4)[0]["pixels"]["wrist"]
    other = real.reset(seed=5)[0]["pixels"]["wrist"]
    assert np.array_equal(first, again)  # seeded: the same episode renders the same
    assert not np.array_equal(first, ideal)  # the camera is not the ideal one
    assert not np.array_equal(first, other)
    # The camera pose is restored after the render: physics never sees the perturbation.
    camera = real._rgb["wrist"]
    before = real.data.cam_xpos[camera.id].copy()
    real._render_views(("wrist",))
    assert np.array_equal(before, real.data.cam_xpos[camera.id])
    clean.close()
    real.close()

"""The default 2D table follows the sun: once the Earth's shadow crosses the low sky the
table gets finer, so twilight stays as accurate as day (measured in kernels/sky/table.py)."""
import pytest

from kernels import atmosphere, quality_model, sky
from kernels.sky import table

# Single scattering: these tests check the single-scattering march (see conftest.single_scattering).
pytestmark = pytest.mark.usefixtures("single_scattering")


@pytest.fixture(scope="module")
def clear_sky():
    return atmosphere.load_preset("earth-clear")


def default_bake_error(model, elevation_deg, **table_size):
    sun = sky.sun_direction(elevation_deg, 250.0)
    rows, cols = quality_model.reference_pixels(600, sun, seed=1)
    reference = quality_model.reference_sky_rgb(model, sun, quality_model.pixel_directions(rows, cols))
    width, height = quality_model.ERROR_IMAGE_SIZE
    bake = sky.bake_equirect(model, sun, width, height, **table_size)
    errors = quality_model.sky_errors(bake.image[rows, cols], reference,
                                      quality_model.display_exposure(reference))
    return errors["relative_max"], bake.parameters


@pytest.mark.parametrize("elevation_deg", [0.0, -4.0])
def test_twilight_default_error_stays_within_three_percent(clear_sky, elevation_deg):
    error, parameters = default_bake_error(clear_sky, elevation_deg)
    assert parameters["table_zenith"] == list(table.LOW_SUN_ZENITH_ROWS)
    assert parameters["table_azimuth"] == table.LOW_SUN_AZIMUTH_COLUMNS
    assert error <= 0.03, error
    # the day-time grid really is worse here, which is why the default switches
    coarse_error, _ = default_bake_error(clear_sky, elevation_deg, table_zenith=table.DEFAULT_ZENITH_ROWS,
                                         table_azimuth=table.DEFAULT_AZIMUTH_COLUMNS)
    assert coarse_error > 1.5 * error, (coarse_error, error)


def test_day_keeps_the_cheaper_table(clear_sky):
    error, parameters = default_bake_error(clear_sky, 30.0)
    assert parameters["table_zenith"] == list(table.DEFAULT_ZENITH_ROWS)
    assert error <= 0.01, error

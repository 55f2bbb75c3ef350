import numpy as np

from locar.core.noise import TABLE_SIZE, fill_normals, kernel_seed, normal_table


def test_table_noise_is_standard_normal_and_deterministic():
    rng = np.random.default_rng(0)
    table = normal_table(rng)
    assert table.shape == (TABLE_SIZE,) and table.dtype == np.float32
    out = np.empty(200_000, dtype=np.float32)
    seed = kernel_seed(rng)
    fill_normals(table, seed, out)
    assert abs(out.mean()) < 0.01 and abs(out.std() - 1.0) < 0.01
    assert abs(np.mean(out[:-1] * out[1:])) < 0.01  # consecutive draws uncorrelated
    again = np.empty_like(out)
    fill_normals(table, seed, again)
    np.testing.assert_array_equal(out, again)
    fill_normals(table, kernel_seed(rng), again)
    assert not np.array_equal(out, again)

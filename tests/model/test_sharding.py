import os
import subprocess
import sys
import textwrap

import pytest


@pytest.mark.extensive  # a two-device run in a fresh process (README: the slow cases)
def test_rows_sharded_over_two_host_devices_give_the_same_image():
    """XLA_FLAGS must be set before JAX starts, hence a subprocess."""
    code = textwrap.dedent(
        """
        import jax, numpy as np, jaxfur
        assert jax.device_count() == 2, jax.devices()
        gb, lights = jaxfur.analytic_scene("sphere", 32, wetness="height")
        wd = jaxfur.WetDry.default()
        a = np.asarray(jaxfur.shade(gb, wd, lights, fu=0.4))
        sharded = jaxfur.shard_rows(gb)
        assert len(sharded.normal.sharding.device_set) == 2
        b = jaxfur.shade(sharded, wd, lights, fu=0.4)
        assert len(b.sharding.device_set) == 2
        np.testing.assert_allclose(np.asarray(b), a, rtol=1e-6, atol=1e-7)
        try:
            jaxfur.shard_rows(jaxfur.analytic_scene("sphere", 33).gbuffer)
        except ValueError as e:
            assert "divisible" in str(e)
        else:
            raise AssertionError("odd height accepted")
        print("ok")
        """
    )
    env = dict(
        os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu"
    )
    r = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip().endswith("ok")

"""What every run records about its machine: enough to tell two hosts with the same features apart."""

import json
import sys

import pytest

from mpo.provenance import machine, run_info


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/cpuinfo and /sys")
def test_machine_names_the_chip_its_caches_and_features():
    m = machine()
    assert m["cpu_model"] and isinstance(m["cpu_model"], str)
    family, model, stepping = m["cpu_family_model"].split("/")
    assert all(x.isdigit() for x in (family, model, stepping))
    assert m["cpu_caches"] and set(m["cpu_caches"]) <= {"L1d", "L1i", "L2", "L3", "L4"}
    assert all(size[:-1].isdigit() for size in m["cpu_caches"].values())
    assert set(m["cpu_flags"]) <= {"avx2", "fma", "avx512f", "avx512_bf16", "amx_bf16"}


def test_run_info_is_json_and_names_versions_and_commit():
    info = json.loads(json.dumps(run_info(seed=3)))
    assert info["seed"] == 3 and info["versions"]["numpy"] and "machine" in info and "git_commit" in info

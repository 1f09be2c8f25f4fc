"""IndexConfig and ExportConfig validate themselves, naming their fields (the command layer
shows them as flags)."""

import pytest

from holodex_cli.errors import UsageError
from holodex_cli.knn.export import ExportConfig
from holodex_cli.knn.index_store import IndexConfig
from holodex_cli.vinn_core.options import VinnOptions


@pytest.mark.parametrize("changes, message", [
    (dict(index_type="annoy"), "unknown index type 'annoy'; choose one of auto, flat, hnsw, ivf"),
    (dict(batch_size=0), "^`batch_size` must be >= 1, got 0$"),
    (dict(hnsw_m=0), "^`hnsw_m` must be >= 1, got 0$"),
    (dict(ivf_nprobe=-2), "^`ivf_nprobe` must be >= 1, got -2$"),
    (dict(ivf_nlist=0), "^`ivf_nlist` must be >= 1, got 0$"),
    (dict(threads=0), "^`threads` must be >= 1, got 0$"),
    (dict(k_ahead=-1), "^`k_ahead` must be >= 0, got -1$"),
])
def test_bad_settings_are_refused_by_name(changes, message):
    with pytest.raises(UsageError, match=message):
        IndexConfig(**changes).validate()


def test_defaults_and_unset_fields_pass():
    cfg = IndexConfig()
    assert cfg.validate() is cfg
    IndexConfig(k_ahead=0, threads=None, ivf_nlist=None, index_type="hnsw").validate()


def test_export_config_checks_the_quantization_and_the_rule():
    assert ExportConfig(quantize="int8").validate().quantize == "int8"
    with pytest.raises(UsageError, match="unknown quantization 'fp4'; choose int8 \\(or none\\)"):
        ExportConfig(quantize="fp4").validate()
    with pytest.raises(UsageError, match="`buffer` must be an integer >= 0, got -1"):
        ExportConfig(options=VinnOptions(buffer=-1)).validate()

"""The committed checkpoints of the long runs (results/*/*/checkpoint.npz, format 2) load into
the run's engine and measurements, and write back the same arrays under the same keys: a run
in flight resumes through this code unchanged. The committed files are only read (copied to
a temporary run folder first)."""
import json
import shutil

import numpy as np
import pytest

from drumdem import checkpoint_file
from drumdem.config import RunConfig
from drumdem.protocol import CHECKPOINT, DrumRun, make_engine

from _shared import CHECKPOINT_IDS, COMMITTED_CHECKPOINTS


@pytest.mark.skipif(not COMMITTED_CHECKPOINTS, reason="no committed checkpoint")
@pytest.mark.parametrize("path", COMMITTED_CHECKPOINTS, ids=CHECKPOINT_IDS)
def test_committed_checkpoint_loads_and_saves_back_the_same_arrays(path, tmp_path):
    cfg = RunConfig(json.loads((path.parent / "config.json").read_text())["config"])
    folder = tmp_path / "run"
    folder.mkdir()
    try:
        # a run in flight in this checkout replaces its checkpoint (atomically) and removes
        # it when it completes: test the copy, as it was when taken
        shutil.copy(path, folder / CHECKPOINT)
    except FileNotFoundError:
        pytest.skip(f"{path.parent.name}: the run completed since collection (checkpoint removed)")
    run = DrumRun(cfg, folder, resume=True, progress=False, threads=1, log=lambda m: None)
    engine = make_engine(cfg, 1)
    measurements = run._measurement_list(*run._measures)
    meta = run._load_checkpoint(engine, measurements)
    original = checkpoint_file.read(folder / CHECKPOINT)   # packed arrays unpacked
    # engine and measurement state as restored, in the checkpoint's own keys and layout
    arrays = {f"engine_{k}": v for k, v in engine.state().items()}
    for m in measurements:
        m.save(arrays)
    for k, a in arrays.items():
        if k == "engine_grain_order" and k not in original:
            # written before the grains' memory order was recorded: restored z-major (0)
            assert np.array_equal(a, [0.0]), a
            continue
        assert k in original, k
        b = original[k]
        assert a.shape == b.shape and np.array_equal(np.asarray(a, dtype=b.dtype), b), k
    assert set(original) - set(arrays) == {"meta"}
    old_meta = json.loads(bytes(original["meta"]).decode())
    assert meta["phase"] == old_meta["phase"] and meta["chunk"] == old_meta["chunk"]
    assert meta["resumed"] == old_meta.get("resumed", 0) + 1
    assert run._omega == old_meta["omega"]
    engine.close()

from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data():
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared data not found at {SHARED_DATA} (the project's real data lives beside the repo)")
    return SHARED_DATA


@pytest.fixture(scope="session")
def human64():
    from torchtrack import BodyModel
    return BodyModel("human", dtype=torch.float64)


@pytest.fixture(scope="session")
def arm64():
    from torchtrack import BodyModel
    return BodyModel("arm", dtype=torch.float64)

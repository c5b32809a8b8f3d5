import os

import pytest
import torch

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")


@pytest.fixture(autouse=True)
def _float64_and_seed():
    """FE checks run in float64 with a fixed seed; the default dtype is restored afterwards."""
    old = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    torch.manual_seed(0)
    yield
    torch.set_default_dtype(old)


@pytest.fixture
def one_thread():
    """One intra-op thread for modules of small dense kernels (``pytestmark =
    pytest.mark.usefixtures("one_thread")``): as fast on an idle machine and several times faster
    on a loaded one, where thread hand-offs dominate tiny tensor ops."""
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)

import os

# One thread per test process, for torch and for the BLAS and OpenMP pools (read when their
# libraries load, hence before the imports; example scripts run as subprocesses inherit it).
# The suite's problems are small, where thread hand-offs cost more than they save; `make test`
# runs one pytest-xdist worker per core instead.
for _pool in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_pool] = "1"
os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _float64_and_seed():
    """FE checks run in float64 with a fixed seed; the default dtype is restored afterwards."""
    old = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    torch.manual_seed(0)
    yield
    torch.set_default_dtype(old)

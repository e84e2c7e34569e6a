import os
import signal
import sys

import pytest
import torch

# Tests import the top-level scripts (envs, sac, sarc, ...) as modules, and the tools (scripts/) and
# the analyses behind the pages (scripts/analysis/) too.
_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [_ROOT, os.path.join(_ROOT, "scripts"), os.path.join(_ROOT, "scripts", "analysis")]


@pytest.fixture(autouse=True)
def keep_signal_handlers():
    """train() installs SIGTERM/SIGINT handlers; give pytest its own back after each test."""
    saved = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
    yield
    for s, h in saved.items():
        signal.signal(s, h)


@pytest.fixture(scope="session", autouse=True)
def one_thread():
    """One intra-op thread here and in the scripts the tests start: the test networks are tiny,
    and two threads on a busy 2-core machine slow each gradient step by an order of magnitude."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("OMP_NUM_THREADS", "1")
        yield
    torch.set_num_threads(threads)


# Runs that a module's tests share (module-scoped fixtures), each made once: with pytest-xdist
# (the README's `-n 2 --dist loadgroup`), the tests that use one go to the same worker.
SHARED_RUNS = ("full_run", "finished_run", "tiny_run", "video_run", "autotune_run", "enjoy_run")


@pytest.hookimpl(tryfirst=True)  # before xdist's own hook, which reads the marks
def pytest_collection_modifyitems(items):
    for item in items:
        for name in SHARED_RUNS:
            if name in item.fixturenames:
                item.add_marker(pytest.mark.xdist_group(name))

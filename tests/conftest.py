import pytest
import torch


@pytest.fixture(autouse=True)
def one_torch_thread():
    """Every test runs at 1 torch thread and leaves the count as it found it: tiny GEMMs gain nothing
    from a second thread, and on a busy 2-core machine spinning OpenMP threads run 10-40x slower.
    (The loop sets its own counts from its config; this restores them afterwards.)"""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def cli_error(args, capsys) -> tuple[int, list[str], str]:
    """Run `evo-ued ARGS` in-process (the same main() the console script calls, to keep the suite fast):
    (exit status, the non-empty stderr lines, the whole stderr)."""
    from evo_ued.cli import main

    try:
        code = main(args)
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    err = capsys.readouterr().err
    return code, [ln for ln in err.splitlines() if ln.strip()], err

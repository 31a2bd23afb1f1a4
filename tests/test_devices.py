"""Device placement: the algorithm never names a device itself, so ``device="cuda"`` moves all of it."""

import re
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "sb3_hrl"
HARD_CODED = re.compile(r"""device\s*=\s*["'](cpu|cuda)|\.cuda\(|\.to\(\s*["'](cpu|cuda)""")
# The one CPU object on purpose: the seeded generator (its draws are moved to the model's device), and reading a
# zip's data on the CPU before the model exists.
ALLOWED = {
    ("hier_td3/hier_td3.py", 'self._generator = th.Generator(device="cpu")'),
    ("hier_td3/hier_td3.py", 'data, params, _ = load_from_zip_file(path, device="cpu", custom_objects=custom_objects, load_data=True)'),
    ("adjacency.py", 'self, n: int, generator: th.Generator, device: th.device | str = "cpu"'),
}
TOOLS = ("benchmark/", "plot.py")  # command-line tools take --device and report on it


def test_no_tensor_is_placed_on_a_hard_coded_device() -> None:
    found = set()
    for path in PACKAGE.rglob("*.py"):
        name = path.relative_to(PACKAGE).as_posix()
        if name.startswith(TOOLS):
            continue
        for line in path.read_text().splitlines():
            if HARD_CODED.search(line):
                found.add((name, line.strip()))
    assert found <= ALLOWED, f"hard-coded devices: {sorted(found - ALLOWED)}"


def test_the_check_catches_a_hard_coded_device() -> None:
    assert HARD_CODED.search('x = th.zeros(3, device="cuda")') and HARD_CODED.search("x.cuda()")
    assert not HARD_CODED.search("x = th.zeros(3, device=self.device)")

"""Every Python code block of README.md and docs/PYTHON.md runs as written: each in a fresh
folder holding what the text says it needs (`hopper-random.hdf5`, a 20,000-step random Hopper
dataset, and for the ONNX block `policy.onnx`, exported with `maple export` from a run of the
block before it). Each block's wall time is printed (`scripts/test_python.sh -s`), the figure
the docs state beside it."""

import os
import re
import subprocess
import time

import pytest

from conftest import random_hopper, write_d4rl
from test_errors import REPO, maple_binary

DOCS = ["README.md", os.path.join("docs", "PYTHON.md")]


def python_blocks():
    """`(file, index, code)` of every ```python block of the docs, in order."""
    out = []
    for doc in DOCS:
        with open(os.path.join(REPO, doc)) as f:
            text = f.read()
        for i, code in enumerate(re.findall(r"^```python\n(.*?)^```$", text, re.S | re.M)):
            out.append((doc, i, code))
    return out


@pytest.fixture(scope="module")
def docs_data(tmp_path_factory):
    """The README's `hopper-random.hdf5`: 20,000 steps of a random Hopper-v4 policy."""
    path = tmp_path_factory.mktemp("docs-data") / "hopper-random.hdf5"
    write_d4rl(path, random_hopper(20000, seed=0))
    return path


def test_the_docs_have_python_blocks():
    files = {doc for doc, _, _ in python_blocks()}
    assert files == set(DOCS), files


@pytest.mark.parametrize("doc,index,code", python_blocks(),
                         ids=[f"{d}#{i}" for d, i, _ in python_blocks()])
def test_a_python_block_of_the_docs_runs_as_written(doc, index, code, tmp_path, docs_data,
                                                    monkeypatch):
    os.symlink(docs_data, tmp_path / "hopper-random.hdf5")
    monkeypatch.chdir(tmp_path)
    if "policy.onnx" in code:
        maple = maple_binary()
        assert maple is not None, "scripts/test_python.sh builds the maple binary first"
        import maple_rs
        run = maple_rs.train("maple", "hopper-random.hdf5", "hopper", "runs/R", epochs=2,
                             reduced=True, progress=False)
        subprocess.run([maple, "export", run, "--onnx", "policy.onnx"], check=True,
                       capture_output=True)
    t0 = time.time()
    exec(compile(code, f"{doc} python block {index}", "exec"), {"__name__": "__docs__"})
    print(f"\n{doc} python block {index}: {time.time() - t0:.1f} s")

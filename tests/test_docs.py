import contextlib
import io
import os.path as osp
import re

import pytest

ROOT = osp.dirname(osp.dirname(osp.abspath(__file__)))
HEADINGS = {'README.md': '## PyG layers on your own graph',
            'docs/architecture.md': '## Using the layers on your own graph'}


def example(path, heading):
    with open(osp.join(ROOT, path)) as f:
        text = f.read()
    section = text[text.index(heading):]
    return re.search(r'```python\n(.*?)```', section, re.S).group(1)


@pytest.mark.parametrize('path', sorted(HEADINGS))
def test_layer_example_runs_as_documented(path):
    # The example runs and prints what its comments say.
    code = example(path, HEADINGS[path])
    expected = [line.split('# ')[-1] for line in code.splitlines()
                if line.startswith('print(')]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, path, 'exec'), {})
    assert out.getvalue().splitlines() == expected
    assert len(code.splitlines()) <= 30

"""The documented example case (docs/usage.md) is the file in examples/, character for character."""
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_documented_example_case_is_examples_shear_wave():
    readme = (REPO / "docs" / "usage.md").read_text()
    start = readme.index("## Writing your own case")
    i = readme.index("```python\n", start) + len("```python\n")
    j = readme.index("```\n", i)
    assert readme[i:j] == (REPO / "examples" / "shear_wave.py").read_text()


def test_no_reference_to_the_old_example_name():
    for path in [REPO / "README.md", REPO / "docs" / "usage.md", *sorted((REPO / "tests").glob("*.py")), *sorted((REPO / "studies").glob("*.toml"))]:
        if path.name != Path(__file__).name:
            assert "my_couette_case" not in path.read_text(), path

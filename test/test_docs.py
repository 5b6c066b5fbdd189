"""The README's parameter tables are the schema's."""

from pathlib import Path

from ehcascade_ros.docs import BEGIN, END, tables


def test_readme_parameter_tables_are_up_to_date():
    doc = (Path(__file__).resolve().parents[1] / 'README.md').read_text()
    block = doc[doc.index(BEGIN):doc.index(END) + len(END)]
    assert block == tables(), 'run: python -m ehcascade_ros.docs --write README.md'

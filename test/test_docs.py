"""The README's parameter tables are the schema's."""

from pathlib import Path

from ehcascade_ros.docs import BEGIN, END, tables


def test_readme_parameter_tables_are_up_to_date():
    doc = (Path(__file__).resolve().parents[1] / 'README.md').read_text()
    block = doc[doc.index(BEGIN):doc.index(END) + len(END)]
    assert block == tables(), 'run: python -m ehcascade_ros.docs --write README.md'


def test_every_in_page_link_of_the_readme_names_a_heading():
    """The front page's contents and the cross references land on a section (GitHub's anchors: the
    heading lower-cased, punctuation but '-' and '_' dropped, spaces to '-')."""
    import re
    text = (Path(__file__).resolve().parents[1] / 'README.md').read_text()
    anchors = {re.sub(r'[^\w\- ]', '', h.strip().lower()).replace(' ', '-')
               for h in re.findall(r'^#{1,6} (.+)$', text, re.M)}
    links = set(re.findall(r'\]\(#([^)]+)\)', text))
    assert len(links) >= 10
    assert not sorted(links - anchors), sorted(links - anchors)

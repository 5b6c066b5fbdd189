"""The manual's parameter tables are the schema's; every link of the front page and the manual
lands; the front page stays short and the docs speak of the package as it is."""

import re
from pathlib import Path

from ehcascade_ros.tools.docs import BEGIN, END, tables

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / 'README.md'] + sorted((ROOT / 'doc').glob('*.md'))


def test_parameter_tables_are_up_to_date():
    doc = (ROOT / 'doc' / 'parameters.md').read_text()
    block = doc[doc.index(BEGIN):doc.index(END) + len(END)]
    assert block == tables(), 'run: python -m ehcascade_ros.tools.docs --write doc/parameters.md'


def _anchors(text: str) -> set[str]:
    """GitHub's anchors of a page's headings (outside code blocks): the heading lower-cased,
    punctuation but '-' and '_' dropped, spaces to '-'."""
    out, fence = set(), False
    for line in text.splitlines():
        if line.startswith('```'):
            fence = not fence
        elif not fence and (m := re.match(r'^#{1,6} (.+)$', line)):
            out.add(re.sub(r'[^\w\- ]', '', m.group(1).strip().lower()).replace(' ', '-'))
    return out


def _links(text: str) -> list[str]:
    """The targets of the page's Markdown links and images, outside code blocks and spans."""
    text = re.sub(r'^```.*?^```', '', text, flags=re.M | re.S)
    text = re.sub(r'`[^`\n]*`', '', text)
    return re.findall(r'\]\(([^)\s]+)\)', text)


def broken_links(pages=PAGES, root=ROOT) -> tuple[int, list[str]]:
    """(links checked, the broken ones as 'page: target (why)'). Files under root/out are written by
    make demo and not committed: a link must name them from the page's place, but they need not
    exist."""
    checked, broken = 0, []
    for page in pages:
        for target in _links(page.read_text()):
            if re.match(r'[a-z][a-z0-9+.-]*:', target):         # https:, mailto: ...
                continue
            checked += 1
            name, _, anchor = target.partition('#')
            path = (page.parent / name).resolve() if name else page
            where = f'{page.relative_to(root)}: {target}'
            if path.is_relative_to(root / 'out'):
                if anchor:
                    broken.append(f'{where} (an anchor into a generated file)')
                continue
            if not path.exists():
                broken.append(f'{where} (no such path)')
            elif anchor and (path.suffix != '.md' or anchor not in _anchors(path.read_text())):
                broken.append(f'{where} (no such heading in {path.relative_to(root)})')
    return checked, broken


def test_every_link_of_the_readme_and_the_manual_lands():
    """In-page anchors name a heading of the page, links to another page a heading of that page,
    and relative file links an existing path (make demo's out/ excepted)."""
    assert len(PAGES) >= 12, PAGES
    checked, broken = broken_links()
    assert checked >= 50, checked
    assert not broken, broken


def test_the_link_check_sees_a_broken_link(tmp_path):
    """The link check itself fails on a missing heading, page and file."""
    page = tmp_path / 'page.md'
    (tmp_path / 'other.md').write_text('# Other\n\n## A heading\n')
    page.write_text('# Page\n\n[a](#page) [b](other.md#a-heading) [c](other.md)\n'
                    '[d](#nowhere) [e](other.md#nowhere) [f](missing.md) [g](nothing/x.png)\n'
                    '`[h](#in-a-code-span)`\n```\n[i](#in-a-block)\n```\n')
    checked, broken = broken_links([page], tmp_path)
    assert checked == 7
    assert [b.split(': ')[1].split(' ')[0] for b in broken] == [
        '#nowhere', 'other.md#nowhere', 'missing.md', 'nothing/x.png']


def test_the_front_page_is_short_and_no_page_speaks_of_issues():
    readme = (ROOT / 'README.md').read_text()
    assert len(readme.splitlines()) <= 250, len(readme.splitlines())
    for page in PAGES:
        hits = re.findall(r'.{0,30}issues? ?\d+.{0,30}', page.read_text(), re.I)
        assert not hits, (page.relative_to(ROOT), hits)


def _manual_text() -> str:
    return '\n'.join(p.read_text() for p in sorted((ROOT / 'doc').glob('*.md')))


def test_the_manual_names_every_topic_executable_and_parameter_and_sphinx_sees_every_page():
    """Every topic of the registry is in the manual's topic table (doc/nodes.md), every
    executable of setup.py and every node's every parameter in the manual, and every page in the
    Sphinx index's toctree (make docs builds them with warnings as errors)."""
    import ast
    from ehcascade_ros.core import topics
    from ehcascade_ros.core.config import node_infos
    nodes_page = (ROOT / 'doc' / 'nodes.md').read_text()
    table = nodes_page[nodes_page.index('## Topics'):]
    # (a node's private topic may be named for every node at once: /<node>/applied_parameters)
    missing_topics = [t.path for t in topics.TOPICS if f'`{t.path}`' not in table
                      and not (t.node and f'`/<node>/{t.name}`' in table)]
    assert not missing_topics, missing_topics
    setup = ast.parse((ROOT / 'setup.py').read_text())
    scripts = [s.value.split(' = ')[0] for s in ast.walk(setup)
               if isinstance(s, ast.Constant) and isinstance(s.value, str) and ' = ehcascade_ros.'
               in s.value and ':main' in s.value]
    assert len(scripts) >= 12, scripts
    manual = _manual_text()
    assert not [s for s in scripts if f'`{s}`' not in manual and f'{s} ' not in manual], scripts
    params = (ROOT / 'doc' / 'parameters.md').read_text()
    unnamed = [f'{node}.{name}' for node in topics.PARAMETER_NODES
               for name in node_infos(node) if f'`{name}`' not in params]
    assert not unnamed, unnamed
    index = (ROOT / 'doc' / 'index.md').read_text()
    toc = [line.strip() for line in index[index.index('```{toctree}'):].split('```')[1]
           .splitlines()[1:] if line.strip() and not line.strip().startswith(':')]
    pages = sorted(p.stem for p in (ROOT / 'doc').glob('*.md') if p.stem != 'index')
    assert sorted(toc) == pages, (toc, pages)

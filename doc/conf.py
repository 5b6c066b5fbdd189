"""Sphinx configuration of the manual (myst-parser reads the Markdown pages as they are on GitHub).

``make docs`` builds it with warnings as errors into out/docs; rosdoc2 finds this directory in its
standard place (doc/ with conf.py) and wraps the same pages.
"""

project = 'ehcascade_ros'
author = 'ehcascade_ros maintainers'
extensions = ['myst_parser']
source_suffix = {'.md': 'markdown'}
master_doc = 'index'
exclude_patterns = ['_build']
#: GitHub's heading anchors (the pages link to #section-names as GitHub renders them)
myst_heading_anchors = 4
suppress_warnings = [
    # the figures are what `make demo` writes into out/, not committed: a build before the demo
    # shows their alt text
    'image.not_readable',
]
html_theme = 'alabaster'


def setup(app):
    # the node graph is a mermaid block (GitHub draws it); Sphinx shows its text
    from pygments.lexers.special import TextLexer
    app.add_lexer('mermaid', TextLexer)

"""MkDocs hooks of the documentation site (`mkdocs.yml`, `hooks:`).

- (The notebooks, committed with their outputs, are `docs/examples/*.ipynb`, links to
  `notebooks/`, rendered by mkdocs-jupyter without running them.)
- `<!-- contforce:config-reference -->` and `<!-- contforce:cli-reference -->` in a page
  are replaced by the reference generated from the registry and the parsers
  (`contforce.apps._reference`), so that no key is documented twice.
"""

from __future__ import annotations


def on_page_markdown(markdown, page, config, files):
    if "<!-- contforce:" not in markdown:
        return markdown
    from contforce.apps._reference import cli_reference, config_reference

    for marker, make in (("<!-- contforce:config-reference -->", config_reference),
                         ("<!-- contforce:cli-reference -->", cli_reference)):
        if marker in markdown:
            markdown = markdown.replace(marker, make())
    return markdown

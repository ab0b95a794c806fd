# `make docs` builds the site into site/ (MkDocs with Material; the API from the docstrings by
# mkdocstrings; the command line from the program and the scenario keys from the schema, by the hook)
site_name: elsync
site_description: Output coordination control of Euler–Lagrange systems (Kyrkjebø, MIC 2015)
docs_dir: docs
site_dir: site
use_directory_urls: false  # (site/index.html opens from the disk, no server)
strict: true
theme:
  name: material
  features: [navigation.sections, navigation.top, content.code.copy, search.highlight]
  palette:
    primary: indigo
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Applications:
      - Ships: ships.md
      - Robot arms: robots.md
  - Extending: extending.md
  - In a control loop: control-loop.md
  - Reference:
      - Scenario files: scenarios.md
      - Command line: cli.md
      - Python API: api.md
  - Theory: theory.md
  - Speed:
      - Now: benchmarks.md
      - How it got here: speed-history.md
  - Testing: testing.md
hooks:
  - docs/_hooks.py
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - attr_list
  - pymdownx.superfences
  - pymdownx.details
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
exclude_docs: |
  _hooks.py
  *.svg
plugins:
  - search
  - offline  # (Material's way to search a site opened from the disk)
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: false
            heading_level: 3
            members_order: source
            show_signature_annotations: true
            separate_signature: true

site_name: contforce
site_description: Probabilistic, deflection-based force sensing for continuum robots, in JAX
repo_name: contforce
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.suggest
  palette:
    - scheme: default
      primary: indigo

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: !relative $docs_dir
      check_paths: true

extra_javascript:
  - _static/mathjax.js
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js

hooks:
  - docs/_hooks.py

plugins:
  - search
  - mkdocs-jupyter:
      execute: false
      include: ["*.ipynb"]
      ignore_h1_titles: true
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            show_signature_annotations: false
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            heading_level: 3

exclude_docs: |
  _hooks.py
  benchmarks/

not_in_nav: |
  lab-notes.md

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Guide:
      - The robot models: models.md
      - The model interface: guide/model-interface.md
      - Choosing a filter: guide/filters.md
      - Calibration: guide/calibration.md
      - Units: guide/units.md
      - Compilation and speed: guide/compilation.md
  - Command line:
      - The commands: cli.md
      - Configuration reference: config-reference.md
  - Examples:
      - Reproducing the paper: examples/01_reproducing_the_paper.ipynb
      - API tutorial: examples/02_api_tutorial.ipynb
      - Sensor accuracy: examples/03_sensor_accuracy.ipynb
      - Spatial force sensing: examples/04_spatial_force_sensing.ipynb
  - API reference:
      - Robot models: api/models.md
      - Filters and estimators: api/estimation.md
      - Bounds and sensor design: api/analysis.md
      - Simulation: api/simulation.md
      - Calibration: api/calibration.md
      - Core and numerics: api/core.md
  - Benchmarks: benchmarks.md
  - FAQ: faq.md

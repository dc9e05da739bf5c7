# The documentation site: pip install -e '.[docs]', then `mkdocs serve` (http://127.0.0.1:8000)
# or `mkdocs build` (into site/). tests/test_docs.py builds it with --strict.
site_name: jilc
site_description: JAX batch experiments for constrained iterative learning control (BEA, CO) of robot manipulators
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  hooks.py

theme:
  name: material
  font: false  # no web fonts: the site builds and reads offline
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
    - toc.follow

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - User guide:
      - The main job and its files: guide/main-job.md
      - Configuration: guide/configuration.md
      - Sweeps and presets: guide/sweeps.md
      - "Notebook: exploring results": notebooks/explore.ipynb
  - Your robot: robot.md
  - Learning on your robot: your-robot.md
  - Learning laws: laws.md
  - A real arm: robust.md
  - Reproducing the paper: paper.md
  - The calibration: calibration.md
  - Tuning and identification: tuning.md
  - Scaling out: scaling-out.md
  - Reliability: reliability.md
  - Performance: performance.md
  - Architecture: architecture.md
  - Components of a trial: components.md
  - The model: model.md
  - API reference: api.md
  - Result files: results/README.md

hooks:
  - docs/hooks.py

plugins:
  - search
  - mkdocs-jupyter:
      include: ["*.ipynb"]
      execute: !ENV [JILC_DOCS_EXECUTE, true]
      allow_errors: false
      include_source: true
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              # "q, qd: (..., n)." documents two parameters at once; griffe reads it as one
              # name. tests/test_docs.py checks every Args entry against the signature instead.
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            merge_init_into_class: true
            show_if_no_docstring: false
            heading_level: 2

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight:
      anchor_linenums: false
  - pymdownx.inlinehilite

validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

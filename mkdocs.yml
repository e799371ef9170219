# pbrlab's documentation site: `mkdocs build --strict` (warnings are errors), `mkdocs serve` to browse.
# The figures of `pbrlab reproduce` are drawn at build time by docs/hooks/pbrlab_docs.py.
site_name: pbrlab
site_description: Design, simulate and stress-test controllers of continuous microalgae photobioreactors
docs_dir: docs
exclude_docs: |
  hooks/
strict: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
    - toc.follow
hooks:
  - docs/hooks/pbrlab_docs.py
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true
plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            docstring_section_style: table
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            filters: ["!^_"]
            show_if_no_docstring: false
            summary: true
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - tutorials/index.md
      - Reproduce the paper: tutorials/reproduce.md
      - Write your own controller: tutorials/own-controller.md
      - A sweep on a Dask cluster: tutorials/dask-sweep.md
      - The live reactor: tutorials/live-reactor.md
      - The Gymnasium environment: tutorials/gym.md
  - Modelling choices and errata: modelling.md
  - Fitting a model to data: fit.md
  - Stability margins: margins.md
  - Designing a calibration experiment: design.md
  - Light, the back-light rule and mu control: light.md
  - "The plant's sensors: back light and oxygen rate": sensors.md
  - The adaptive economic MPC: adaptive-mpc.md
  - Reaching the optimum without the right model: adaptive.md
  - The live dashboard: dashboard.md
  - Figures of pbrlab reproduce: figures.md
  - API reference:
      - reference/pbrlab.md
      - Simulation core: reference/core.md
      - pbrlab.models: reference/models.md
      - pbrlab.control: reference/control.md
      - pbrlab.registry: reference/registry.md
      - pbrlab.batch: reference/batch.md
      - pbrlab.sweep: reference/sweep.md
      - pbrlab.tune: reference/tune.md
      - pbrlab.optimal: reference/optimal.md
      - pbrlab.fit: reference/fit.md
      - pbrlab.live: reference/live.md
      - pbrlab.interop: reference/interop.md
      - Studies and figures: reference/study.md

site_name: uavho
site_description: >-
  Cargo-UAV trajectory planning and cell association over LTE networks: 3GPP radio maps,
  Q-learning, baselines and the exact optimum.
docs_dir: docs
site_dir: site
strict: true
# A page is built from docs/*.md; docs/gen_cli.py (the generator of cli.md) is not a page.
exclude_docs: |
  gen_cli.py
  make_figure.py
  __pycache__/
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.suggest
  palette:
    - scheme: default
      toggle:
        icon: material/brightness-7
        name: Dark mode
    - scheme: slate
      toggle:
        icon: material/brightness-4
        name: Light mode
markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - footnotes
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.superfences
nav:
  - Home: index.md
  - Install and quick start: install.md
  - Guide:
      - Sweeps and the report: sweeps.md
      - Planners: planners.md
      - The MDP and Q-learning: qlearning.md
      - Metrics: metrics.md
      - The paper's claims: fidelity.md
      - Interoperability: interop.md
  - Models:
      - Radio maps: radio.md
      - Ray-traced maps: raytracing.md
      - Energy: energy.md
  - Reference:
      - Command line: cli.md
      - Python API: api.md
      - File formats: formats.md
      - Reliability: reliability.md
      - Benchmarks: benchmarks.md
      - Development: development.md

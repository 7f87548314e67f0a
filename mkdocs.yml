# The documentation site: pip install '.[docs]' && mkdocs build --strict (CI: .ci/run).
site_name: navsym
site_description: Decentralized navigation functions for formation control, built and checked.
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  gen_cli.py
  *.py
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Getting started: index.md
  - Tutorial: tutorial.ipynb
  - Scenario files: scenario.md
  - Command line: cli.md
  - Exit codes: exit_codes.md
  - API reference:
      - Overview: api/index.md
      - Scenarios and models: api/models.md
      - Simulation and plots: api/simulation.md
      - Checks and k: api/checks.md
      - Certifier: api/certify.md
      - Closed loop: api/closed_loop.md
      - Embedded C: api/embedded.md
      - Errors and extras: api/errors.md
  - Maths: maths.md
  - Certificates: certificate.md
  - Paper findings: findings.md
  - Benchmarks: benchmarks.md
  - Changelog: changelog.md
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
plugins:
  - search
  - mkdocs-jupyter:
      execute: !ENV [NAVSYM_DOCS_EXECUTE, true]   # the tutorial runs at every build: its figures are real outputs
      allow_errors: false
      include_source: true
      kernel_name: python3
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            merge_init_into_class: true

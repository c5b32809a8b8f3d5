site_name: torchfem
site_description: Differentiable finite elements in PyTorch for computational design and fabrication
repo_name: torchfem
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.superfences
  - pymdownx.highlight
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            members_order: source
            show_root_heading: true
nav:
  - Home: index.md
  - User guide:
      - Getting started: guide/getting-started.md
  - Verification: verification.md
  - Result directories: results.md
  - API reference:
      - torchfem: api/torchfem.md

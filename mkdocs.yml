site_name: torchfem
site_description: Differentiable finite elements in PyTorch for computational design and fabrication
repo_name: torchfem
docs_dir: docs
# the gallery's bookkeeping (mkdocs-gallery's checksums, code objects, timings) stays out of the site
exclude_docs: |
  gallery/*.md5
  gallery/*_codeobj.pickle
  gallery/size.txt
  gallery/mg_execution_times.md
strict: true
theme:
  name: material
  # system fonts: no Google Fonts request when a page opens (nothing is fetched from outside)
  font: false
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - admonition
  - attr_list  # image sizes on the home page
  - md_in_html  # the home page's figure
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.superfences
  - pymdownx.highlight
plugins:
  - search
  # docs/examples/plot_*.py run at build time, each a page of docs/gallery/ (generated, ignored
  # by git) with its pictures and files; TORCHFEM_EXAMPLE_SMALL=1 runs them at the tests' size
  - gallery:
      conf_script: docs/hooks/gallery_conf.py
      examples_dirs: docs/examples
      gallery_dirs: docs/gallery
      filename_pattern: /plot_
      ignore_pattern: /(?!plot_)[^/]*\.py$
      within_subsection_order: FileNameSortKey
      abort_on_example_error: true
      show_memory: false
      capture_repr: []  # a page shows what its example prints, not the repr of a last expression
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            members_order: source
            show_root_heading: true
            # doctests under "Example" (singular) or under no heading render as pycon code;
            # "name : description" field entries keep their text in the Description column
            extensions:
              - docs/hooks/doctest_examples.py
              - docs/hooks/numpy_fields.py
# MathJax served by the site itself (assets/mathjax/, from the django-static-mathjax wheel)
hooks:
  - docs/hooks/mathjax.py
extra_javascript:
  - javascripts/mathjax.js
  - assets/mathjax/tex-mml-chtml.js
nav:
  - Home: index.md
  - Gallery: gallery
  - User guide:
      - Getting started: guide/getting-started.md
      - Result directories: results.md
      - When things go wrong: troubleshooting.md
      - Writing a design method: guide/new-method.md
  - Physics:
      - Elements and meshes: elements.md
      - Stresses and loads: stresses.md
      - Modal analysis: modal.md
      - Periodic homogenization: homogenization.md
      - Microstructure gamuts: gamut.md
      - Topology optimization toolkit: topopt.md
  - Designs:
      - The design domain: domain.md
      - Compliance (SIMP): compliance.md
      - Material (L0 / L2): material.md
      - Appearance by exemplar: appearance.md
      - Frequencies: frequency.md
      - Mass properties: mass.md
      - Stress constraints: stress.md
      - Strength of thin walls: strength.md
      - Two-scale microstructures: twoscale.md
      - Shape edits (stress): shapeedit.md
  - Fabrication: fabrication.md
  - Exports in their programs: exports.md
  - Verification: verification.md
  - Reproducing the papers: reproducing.md
  - Performance: performance.md
  - Choosing a solver: solvers.md
  - API reference:
      - torchfem: api/torchfem.md
      - designs: api/designs.md
      - fabrication: api/fabrication.md

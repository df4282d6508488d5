# The cranejax documentation site: `mkdocs build --strict` (CI, .ci/run) or `mkdocs serve`.
#
# Why mkdocs-material + mkdocstrings rather than Sphinx: the documents are already Markdown (the
# model notes, findings, tuning and robustness write-ups, read on GitHub as they are), and
# mkdocstrings renders the docstrings, written in Markdown-flavoured plain text, without
# converting anything to reStructuredText; griffe reads the source statically, so building the
# API reference imports nothing and needs no JAX. One Python hook (docs/hooks/cranejax_docs.py)
# writes the generated parts (the CLI reference from the argparse parsers and the completeness
# of the API reference) at build time, so that they cannot drift from the code.
site_name: cranejax
site_description: A differentiable JAX simulator of a 5-DOF tower crane under adaptive output-feedback control
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features: [navigation.sections, navigation.top, content.code.copy, search.highlight]

# docs/ also holds data the code and tests read (JSON, PNG, the findings script): it is copied
# as it is; the hook code and the generator script are not pages.
exclude_docs: |
  /hooks/
  *.py

# Pages not in the nav are still built and linked (other pages may be added before the nav
# lists them); broken links and missing anchors fail the strict build.
validation:
  omitted_files: info
  not_found: warn
  absolute_links: info
  unrecognized_links: warn
  anchors: warn

hooks:
  - docs/hooks/cranejax_docs.py

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.details
  - pymdownx.highlight

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 3
            members_order: source
            docstring_style: google
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_signature_annotations: true
            separate_signature: true
            show_if_no_docstring: true
            filters: ["!^_"]

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tune gains for your crane: tune-your-crane.md
  - Fit your crane: fit.md
  - Guides:
      - The simulator from Python: simulator.md
      - Gain tuning in depth: tuning.md
      - Robustness studies: robustness.md
      - Running bigger: running-bigger.md
      - Notebooks: notebooks.md
      - Your own crane (plant files): plant.md
      - Laws under friction: friction_laws.md
      - The acceptance measure: acceptance.md
      - Export to C and Python: export.md
      - Outputs, replay and plots: outputs.md
      - Start-up and the compilation cache: startup.md
  - Background:
      - The model: model.md
      - Findings about the paper: paper-findings.md
      - Findings table: findings/table.md
      - Performance: performance.md
  - Reference:
      - Command line: cli.md
      - API, cranejax: api/cranejax.md
      - API, cranejax.internal: api/internal.md
      - API, tuning: api/tuning.md

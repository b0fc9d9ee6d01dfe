# The API reference: `mkdocs build --strict` (warnings are errors; .ci/run builds it), or
# `mkdocs serve` to read it while writing. The pages are docs/api/; the text is the docstrings.
site_name: handctl API reference
docs_dir: docs/api
site_dir: site
strict: true
nav:
  - Quick start: index.md
  - The controller: controller.md
  - The finger gait: gait.md
  - Hands and plants: plants.md
  - Experiments, benchmarks and replay: benchmarks.md
theme:
  name: mkdocs
# handctl.sim and handctl.benchmarks laid out as installed (docs/mkdocs_hooks.py)
hooks:
  - docs/mkdocs_hooks.py
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [build/docs-src]
          options:
            # the docstrings are prose in the house style (DESIGN.md: units in brackets, shapes)
            # with Sphinx roles for cross-references; the Google parser would read a line
            # "params: ..." as a section header
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            separate_signature: true
            show_signature_annotations: true

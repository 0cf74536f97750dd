site_name: jaxcal
site_description: JAX photogrammetric self-calibrating bundle adjustment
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
  - pymdownx.superfences
  - pymdownx.highlight
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              warnings: false
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]

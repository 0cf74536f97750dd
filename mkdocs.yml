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
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Conventions: conventions.md
  - Guides:
      - adjust (blocks with ground control): guides/adjust.md
      - sfm: guides/sfm.md
      - compare: guides/compare.md
      - calib-diff: guides/calib-diff.md
      - calibrate: guides/calibrate.md
      - calibrate-rig: guides/calibrate-rig.md
      - handeye: guides/handeye.md
      - turntable: guides/turntable.md
      - target and plan-calibration: guides/plan-calibration.md
      - design: guides/design.md
      - simulate and demo: guides/simulate.md
      - sweep: guides/sweep.md
      - literature: guides/literature.md
      - colmap-check: guides/colmap-check.md
      - models, project, unproject: guides/models.md
      - reliability (XLA:CPU hangs): guides/reliability.md
  - Tutorials:
      - A research script: tutorials/research-script.md
      - A residual term of your own: tutorials/custom-term.md
  - Benchmarks: benchmarks.md
  - API reference:
      - jaxcal.camera: reference/camera.md
      - jaxcal.geometry: reference/geometry.md
      - jaxcal.ba: reference/ba.md
      - jaxcal.ba.terms: reference/ba-terms.md
      - jaxcal.ba.result: reference/ba-result.md
      - jaxcal.io: reference/io.md
      - jaxcal.sim: reference/sim.md
      - jaxcal.calib: reference/calib.md
      - jaxcal.block: reference/block.md

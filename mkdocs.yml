# The guide as a site: `make docs` builds it with warnings as errors (mkdocs build --strict) into
# build/site/. Pages are docs/*.md; the API reference is generated from the numpydoc docstrings.
site_name: qpbench-husky
site_description: QP-solver benchmark on the MPC of a thrust-assisted quadruped (Husky beta)
docs_dir: docs
site_dir: build/site
use_directory_urls: false  # the built pages open from disk too (file://), links end in .html
theme:
  name: mkdocs
nav:
  - Home: index.md
  - Robot and controller: robot-and-controller.md
  - Instance log: instance-log.md
  - Solvers: solvers.md
  - Replay benchmark: replay.md
  - Closed-loop benchmark: closed-loop.md
  - Embedded paths: embedded.md
  - Reports and the pick: reports-and-pick.md
  - Campaigns: campaigns.md
  - Command reference: cli.md
  - Performance: performance.md
  - Reliability: RELIABILITY.md
  - Mutation testing: MUTATION.md
  - For developers:
      - Contracts between modules: CONTRACTS.md
      - API reference: api.md
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
validation:
  links:
    not_found: warn
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn
hooks:
  - scripts/mkdocs_hooks.py
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_submodules: false
            members_order: source
            filters: ["!^_"]
            heading_level: 2

# The documentation site: `make docs` builds it into site/, `make test` builds it with --strict (a broken link,
# anchor or API reference fails the suite), `.venv/bin/mkdocs serve -a 127.0.0.1:8001` serves it while editing.
# The build fetches nothing: no social cards, no privacy plugin, no external inventories, no web fonts.
site_name: dse
site_description: Distributed state observers for discrete-time linear systems watched by sensor networks, designed and verified
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  font: false  # the system's fonts: the site neither loads nor needs Google Fonts
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
    - search.highlight

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
  not_found: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            show_symbol_type_heading: true
            members_order: source
            heading_level: 3
            merge_init_into_class: true
            filters: ["!^_"]

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - User guide:
      - The problem document: guide/problem.md
      - The analysis: guide/analysis.md
      - How a design is made and checked: guide/design.md
      - The plan: guide/plan.md
      - Objectives: guide/objectives.md
      - Large networks: guide/large-networks.md
      - Simulations and the Kalman baselines: guide/simulations.md
      - Lost messages: guide/lost-messages.md
      - Late messages: guide/late-messages.md
      - Studies: guide/studies.md
      - Exports and plots: guide/exports.md
      - Continuous-time plants: guide/continuous-time.md
      - The paper's example: guide/paper-example.md
      - "Theory: stochastic simulation": stochastic.md
      - "Theory: the information floor": information_floor.md
      - "Theory: designs for lossy links": lossy_design.md
  - Service guide:
      - Walk-through: service/walkthrough.md
      - The dashboard: guide/dashboard.md
      - Events and polling: service/events.md
      - Webhooks: service/webhooks.md
      - Reliability: service/reliability.md
      - Deployment and configuration: service/deployment.md
      - MATLAB and GNU Octave: service/matlab.md
  - Reference:
      - Python API: reference/api.md
      - HTTP API: reference/http.md
      - Command line: reference/cli.md
  - Benchmarks: benchmarks.md
  - Contributing: contributing.md

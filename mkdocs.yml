# The docs site: `pip install -e ".[docs]"`, then `mkdocs build --strict` (into site/, as .ci/run does) or
# `mkdocs serve`. The built site fetches nothing from the internet: Material's offline plugin (search and
# pages work from file://), no web fonts, no external scripts or styles.
site_name: nemf
site_description: Neural Motion Fields as a Python library and a REST inference service
docs_dir: docs
site_dir: site
strict: true
use_directory_urls: false  # pages open from the file system too (offline plugin)

theme:
  name: material
  font: false  # the system fonts: no Google Fonts request
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

plugins:
  - search
  - offline
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [., clients/python]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            show_if_no_docstring: false
            filters: ["!^_"]

extra:
  # The offline plugin's search runs its worker through iframe-worker's shim on file:// pages; the plugin
  # would load it from unpkg.com unless a polyfill naming iframe-worker is given, so the shim is vendored:
  # npm iframe-worker 1.0.4 (MIT, shim/index.js and LICENSE, unchanged).
  polyfills:
    - assets/vendor/iframe-worker/shim.js

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - User guide:
      - Motion tasks: guide/tasks.md
      - Formats: guide/formats.md
      - Any rig, any rate: guide/rigs.md
      - The service: guide/service.md
      - Deployment and scaling out: guide/deployment.md
      - Python client: guide/client.md
      - Viewer: guide/viewer.md
      - Blender add-on: guide/blender.md
      - Latent maps and filmstrips: guide/pictures.md
      - The library: guide/library.md
      - Data, features and training: guide/training.md
      - CPU kinds and precision: guide/cpu.md
  - Reference:
      - Limits: reference/limits.md
      - HTTP API: reference/http.md
      - Settings: reference/settings.md
      - Commands: reference/commands.md
      - Python API: reference/api.md
  - Method: method.md
  - Benchmarks:
      - Protocols: benchmarks.md
      - How to read the results: results/index.md
      - In-betweening: results/inbetweening.md
      - Reconstruction and synthesis: results/tasks.md
      - Data and the bundled model: results/models.md
      - Speed: results/speed.md
      - Service load: results/service.md
  - Development:
      - Tests, CI and docs: development/index.md
      - Layout: development/layout.md
  - Data and license: license.md

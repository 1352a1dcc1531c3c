# The documentation site: `mkdocs serve` (http://127.0.0.1:8000) or
# `mkdocs build --strict` (into site/, ignored by git). Needs `pip install -e '.[docs]'`.
# The CLI and configuration reference pages are generated at build time by
# docs/hooks/gen_ref.py from the Typer app and the pydantic models; the Python API pages are
# rendered from the docstrings by mkdocstrings.
site_name: spwrap
site_description: Self-play reinforcement learning for competitive multi-agent PettingZoo environments
docs_dir: docs
site_dir: site
# `mkdocs serve` also reloads when a docstring or an example changes.
watch:
  - src
  - examples/plugin-package/src

exclude_docs: |
  hooks/

hooks:
  - docs/hooks/gen_ref.py

# long lines of code blocks wrap in the column (docs/stylesheets/extra.css)
extra_css:
  - stylesheets/extra.css

validation:
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.footer
    - toc.follow
    - search.suggest
    - search.highlight
    - content.code.copy
  palette:
    - media: "(prefers-color-scheme: light)"
      scheme: default
      primary: indigo
      toggle:
        icon: material/brightness-7
        name: Dark mode
    - media: "(prefers-color-scheme: dark)"
      scheme: slate
      primary: indigo
      toggle:
        icon: material/brightness-4
        name: Light mode

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences
  # snippets from the repository root, wherever `mkdocs build -f .../mkdocs.yml` runs
  - pymdownx.snippets:
      base_path: [!relative $config_dir]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src, examples/plugin-package/src]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            separate_signature: true
            show_signature_annotations: true
            merge_init_into_class: true
            show_if_no_docstring: true

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts: concepts.md
  - Env packs:
      - env-packs/index.md
      - arena: env-packs/arena.md
      - drones: env-packs/drones.md
      - mpe_tag: env-packs/mpe_tag.md
      - pettingzoo: env-packs/pettingzoo.md
      - toy: env-packs/toy.md
  - Samplers: samplers.md
  - Backends:
      - ppo_jax: backends/ppo_jax.md
  - Preprocessing: preprocessing.md
  - Evaluation: evaluation.md
  - "Scale: sweeps and Ray": scale.md
  - "Results: the sampler comparison": results.md
  - Security and trust: security.md
  - Plugin author guide: plugin-guide.md
  - Reference:
      - Command line: reference/cli.md
      - Configuration keys: reference/config.md
      - Python API:
          - spwrap.api: reference/python/api.md
          - Self-play environments: reference/python/selfplay.md
          - Plugin interfaces: reference/python/plugins.md
          - spwrap.testing: reference/python/testing.md

# The docs site: `make docs` builds it into site/; `make test` builds it too, strict, so a
# broken link or anchor fails CI.
site_name: cosim
site_description: FMI co-simulation of a tethered-payload deployment and the antenna pointing loop it disturbs
docs_dir: docs
site_dir: site
strict: true
theme:
  name: mkdocs
validation:
  # every link and anchor between pages must resolve (strict makes a warning an error)
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
markdown_extensions:
  - toc:
      permalink: true
      # anchors as GitHub makes them (Unicode kept, no runs of '-' merged), so a link
      # written for GitHub resolves here too and the anchor check holds it to that
      slugify: !!python/object/apply:pymdownx.slugs.slugify {kwds: {case: lower}}
  - tables
  - pymdownx.superfences   # fenced code inside list items, as GitHub renders it
  - mdx_truly_sane_lists:  # 2-space nested lists, as GitHub renders them
      nested_indent: 2
hooks:
  - mkdocs_hooks.py         # lists as GitHub reads them
plugins:
  - search
  - include-markdown       # docs/index.md is the README, its links rewritten
nav:
  - Home: index.md
  - Using cosim: usage.md
  - The Python API: api.md
  - The models:
      - The tether/spacecraft model: tether.md
      - "Tether: equations and decisions": tether-model.md
      - The antenna pointing loop: pointing-loop.md
      - "Pointing loop: equations and decisions": adcs-model.md
  - The FMUs:
      - In FMI hosts: fmus.md
      - The FMI 2.0 contract: fmi-contract.md
      - Hosting and isolation: fmu-hosting.md
      - The bridge into Python: fmi-bridge.md
      - FMI 3.0 twins: fmi3.md
  - The master:
      - The master and the scenarios: scenarios.md
      - Coupling error, step control, events: master.md
  - Studies:
      - Overview, results and cost: study-results.md
      - Study files and running them: studies.md
  - Reliability: reliability.md
  - Cost: cost.md

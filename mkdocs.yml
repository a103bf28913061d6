# The documentation site: `pip install -e '.[docs]' && mkdocs serve` (tests/project/test_docs.py builds it
# with --strict). The pages live in docs/; links out of docs/ (to benchmarks/, klperbench/) are for
# reading on GitHub and are checked on disk by tests/project/test_docs.py, so mkdocs only notes them.
site_name: klperbench
site_description: Experience-replay strategies for TD3, DDPG and SAC, benchmarked
docs_dir: docs
site_dir: site
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
validation:
  links:
    not_found: info
    anchors: warn
    unrecognized_links: info
hooks:
  - docs/hooks/site_links.py  # pages outside docs/ (benchmarks/README.md) on the site, and links pointed at them
exclude_docs: |
  hooks/
  parity_sb3/README.md
  parity_sb3_ddpg/README.md
  parity_sac/README.md
  parity_td3/README.md
  study_td3/index.md
nav:
  - Home: index.md
  - Using it:
      - Parallel runs and ensembles: ensembles.md
      - Runs that survive: runs_that_survive.md
      - Clusters: clusters.md
      - Tasks: tasks.md
      - Goal tasks, HER and n-step returns: goals.md
      - Reports and the viewer: reports.md
      - Bad input: bad_input.md
  - Algorithms:
      - Agents: agents.md
      - Strategies: strategies.md
      - Hyperparameters: hyperparameters.md
      - Presets and ablations: presets.md
  - Extending it:
      - Writing a strategy: writing_a_strategy.md
      - Writing an agent: writing_an_agent.md
      - Writing a task family: writing_a_family.md
      - Architecture: architecture.md
  - Results:
      - Parity with stable-baselines3: parity.md
      - Speed: speed.md
      - The first study: study_td3/README.md
      - "The first study: HalfCheetah report": study_td3/halfcheetah.md
      - Benchmarks and their numbers: benchmarks.md
      - Pre-registration: preregistration.md

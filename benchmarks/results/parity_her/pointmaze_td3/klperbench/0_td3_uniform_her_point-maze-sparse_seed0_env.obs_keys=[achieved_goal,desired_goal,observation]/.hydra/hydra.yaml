hydra:
  run:
    dir: outputs/runs/${now:%Y-%m-%d_%H-%M-%S}_${agent.name}_${buffer.name}${kb_relabel:${relabel.name}}_${kb_safe:${env.name}}_seed${seed}${kb_tag:${hydra.job.override_dirname}}
  sweep:
    dir: /work/main/outputs/parity_her/td3_pointmaze/klperbench
    subdir: ${hydra.job.num}_${agent.name}_${buffer.name}${kb_relabel:${relabel.name}}_${kb_safe:${env.name}}_seed${seed}${kb_tag:${hydra.job.override_dirname}}
  launcher:
    _target_: hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher
    n_jobs: 2
    backend: null
    prefer: processes
    require: null
    verbose: 0
    timeout: null
    pre_dispatch: 2*n_jobs
    batch_size: auto
    temp_folder: null
    max_nbytes: null
    mmap_mode: r
  sweeper:
    _target_: hydra._internal.core_plugins.basic_sweeper.BasicSweeper
    max_batch_size: null
    params: null
  help:
    app_name: klperbench
    header: '${hydra.help.app_name} is powered by Hydra.

      '
    footer: 'Powered by Hydra (https://hydra.cc)

      Use --hydra-help to view Hydra specific help

      '
    template: ${kb_help:}
  hydra_help:
    template: 'Hydra (${hydra.runtime.version})

      See https://hydra.cc for more info.


      == Flags ==

      $FLAGS_HELP


      == Configuration groups ==

      Compose your configuration from those groups (For example, append hydra/job_logging=disabled
      to command line)


      $HYDRA_CONFIG_GROUPS


      Use ''--cfg hydra'' to Show the Hydra config.

      '
    hydra_help: ???
  hydra_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][HYDRA] %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
    root:
      level: INFO
      handlers:
      - console
    loggers:
      logging_example:
        level: DEBUG
    disable_existing_loggers: false
  job_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
      file:
        class: logging.FileHandler
        formatter: simple
        filename: ${hydra.runtime.output_dir}/${hydra.job.name}.log
    root:
      level: INFO
      handlers:
      - console
      - file
    disable_existing_loggers: false
  env: {}
  mode: MULTIRUN
  searchpath: []
  callbacks:
    sweep_report:
      _target_: klperbench.launch.sweep.SweepReport
  output_subdir: .hydra
  overrides:
    hydra:
    - hydra/launcher=joblib
    - hydra.launcher.n_jobs=2
    - hydra.sweep.dir=/work/main/outputs/parity_her/td3_pointmaze/klperbench
    - hydra.mode=MULTIRUN
    task:
    - env=point-maze-sparse
    - agent=td3
    - buffer=uniform
    - seed=0
    - train.total_steps=30000
    - train.start_steps=1000
    - train.eval_every=3000
    - train.eval_episodes=10
    - log.progress=lines
    - train.checkpoint_every=10000
    - relabel=her
    - env.obs_keys=[achieved_goal,desired_goal,observation]
  job:
    name: klperbench
    chdir: false
    override_dirname: env.obs_keys=[achieved_goal,desired_goal,observation],log.progress=lines,train.checkpoint_every=10000,train.eval_episodes=10,train.eval_every=3000,train.start_steps=1000,train.total_steps=30000
    id: klperbench_0
    num: 0
    config_name: config
    env_set: {}
    env_copy: []
    config:
      override_dirname:
        kv_sep: '='
        item_sep: ','
        exclude_keys:
        - agent
        - buffer
        - relabel
        - env
        - seed
        - device
        - threads
        - resume
        - hydra.launcher.n_jobs
  runtime:
    version: 1.3.8
    version_base: '1.3'
    cwd: /work/main/benchmarks
    config_sources:
    - path: hydra.conf
      schema: pkg
      provider: hydra
    - path: klperbench.conf
      schema: pkg
      provider: main
    - path: ''
      schema: structured
      provider: schema
    output_dir: /work/main/outputs/parity_her/td3_pointmaze/klperbench/0_td3_uniform_her_point-maze-sparse_seed0_env.obs_keys=[achieved_goal,desired_goal,observation]
    choices:
      budget: null
      klper_reference: null
      experiment: null
      env: point-maze-sparse
      relabel: her
      buffer: uniform
      agent: td3
      hydra/env: default
      hydra/callbacks: null
      hydra/job_logging: default
      hydra/hydra_logging: default
      hydra/hydra_help: default
      hydra/help: default
      hydra/sweeper: basic
      hydra/launcher: joblib
      hydra/output: default
  verbose: false

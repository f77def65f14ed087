description: >
  soar's honest study (docs/honest-study/, issue 23): does optimism help imitation when the
  critics learn only from the learned reward? Hopper-v5, the shipped expert (16
  demonstrations), critics on the learned reward (soar's default). Run every part with
  `soar run --study studies/honest-study.yaml`, one part with `--part a`; report with
  `soar report docs/honest-study/runs --reference paper --out docs/honest-study/report`.
envs: [Hopper-v5]
critic-reward: [learned]
out: docs/honest-study/runs
workers: 2
parts:
  a:
    description: ML-IRL against ML-IRL+SOAR (L = 4, the paper's sigma 50), 3 seeds, 300k steps
    algos: [ml-irl, ml-irl+soar]
    seeds: 3
    steps: 300000
  b-absorbing:
    description: >
      The remedies, each alone on ML-IRL, 2 seeds, 150k steps (their baseline is part a's
      ml-irl up to 150k - the same seeds and values, its buffer not full by then). This one -
      absorbing states at terminations that are not time limits (DAC).
    algos: [ml-irl]
    seeds: 2
    steps: 150000
    set: {loop.absorbing: [true]}
  b-centre:
    description: Reward centring of the critics' labels.
    algos: [ml-irl]
    seeds: 2
    steps: 150000
    set: {method.reward_center: [true]}
  b-zero-init:
    description: The reward net's output layer initialised at zero.
    algos: [ml-irl]
    seeds: 2
    steps: 150000
    set: {method.reward_zero_init: [true]}
  b-best:
    description: >
      The best remedy by the pre-registered rule (the highest mean score at 150k over the two
      seeds; none beat the baseline by more than noise, so the highest runs: reward centring,
      1028 against 1026) on ML-IRL and ML-IRL+SOAR, 3 seeds, 300k steps, as part a.
    algos: [ml-irl, ml-irl+soar]
    seeds: 3
    steps: 300000
    set: {method.reward_center: [true]}
  c:
    description: >
      CSIL against CSIL+SOAR (L = 4, its Hopper sigma), 3 seeds, 300k steps, as compute allows
      (CSIL's reward is fixed after its BC step - a cleaner test of optimism).
    algos: [csil, csil+soar]
    seeds: 3
    steps: 300000

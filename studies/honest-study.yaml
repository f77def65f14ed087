description: >
  soar's honest study (docs/honest-study/, issue 23), part a: does optimism help imitation when
  the critics learn only from the learned reward? Hopper-v5, ML-IRL against ML-IRL+SOAR (L = 4,
  the paper's sigma 50), critics on the learned reward (soar's default), 3 seeds, 300k
  policy-phase steps, the shipped expert. Report it with
  `soar report docs/honest-study/runs --reference paper --out docs/honest-study/report`.
algos: [ml-irl, ml-irl+soar]
envs: [Hopper-v5]
critic-reward: [learned]
seeds: 3
steps: 300000
out: docs/honest-study/runs
workers: 2

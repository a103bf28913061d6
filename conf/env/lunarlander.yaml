# LunarLander-v3 with continuous actions (the paper's LunarLanderContinuous-v2).
name: lunarlander
id: LunarLander-v3
family: gymnasium
kwargs:
  continuous: true

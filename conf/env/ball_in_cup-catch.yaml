# DeepMind Control Suite ball_in_cup-catch (1,000-step episodes, truncated; observation keys in the task's order).
name: ball_in_cup-catch
family: dmc
id: null
domain: ball_in_cup
task: catch

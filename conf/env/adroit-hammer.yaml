# gymnasium-robotics AdroitHandHammer-v1 (dense reward; flat observation = observation + desired_goal where the task has goals).
name: adroit-hammer
family: robotics
id: AdroitHandHammer-v1

# gymnasium-robotics AdroitHandRelocate-v1 (dense reward; flat observation = observation + desired_goal where the task has goals).
name: adroit-relocate
family: robotics
id: AdroitHandRelocate-v1

# gymnasium-robotics AdroitHandPen-v1 (dense reward; flat observation = observation + desired_goal where the task has goals).
name: adroit-pen
family: robotics
id: AdroitHandPen-v1

# gymnasium-robotics AdroitHandDoor-v1 (dense reward; flat observation = observation + desired_goal where the task has goals).
name: adroit-door
family: robotics
id: AdroitHandDoor-v1

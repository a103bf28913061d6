# HalfCheetah-v5: Gymnasium MuJoCo (the paper used the -v2 task; -v5 is today's maintained version).
name: halfcheetah
id: HalfCheetah-v5
family: gymnasium

"""The correction policy: imitation environment, reward, PPO training, numpy inference."""

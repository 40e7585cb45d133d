"""Networks: the depth net (DispNet) and the pose nets (PoseNet, PoseExpNet)."""

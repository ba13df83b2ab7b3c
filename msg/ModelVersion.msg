# An online model the learner (hdif adapt_node) accepted: a checkpoint on disk and what identifies it.
# Published latched on hdif/model_version; costmap_node (~adapt_topic) loads and swaps it in.
Header header
# 1, 2, ...: the checkpoint's folder <dir>/v0001, <dir>/v0002, ...
uint32 version
# The checkpoint's path without suffix (<path>.json and <path>.safetensors).
string path
# SHA-256 of the tensor file (tensors_sha256 in the checkpoint's JSON); a different file is refused.
string sha256
# MSE of the mean cost on the held-out slice of new samples, and on the prior validation set.
float64 new_mse
float64 prior_mse
# Online samples the learner had taken in when it accepted this version.
uint32 samples

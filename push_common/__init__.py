"""The bottom layer: what every package of the push system shares (geometry, world description,
node runtime, QoS profiles, status names). It imports none of the packages above it."""

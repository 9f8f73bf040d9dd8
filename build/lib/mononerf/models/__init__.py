"""Networks of MonoNeRF: depth encoder, pose encoder, multiplane NeRF decoder and the autoencoder."""

"""Networks as TensorDictModules: belief encoder, point decoder, renderer, policies, critics."""

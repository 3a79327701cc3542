# ALTO (thesis §3.4): a SiamFC-family generator G trained against a patch discriminator D.
#   siamtrack-train model=alto
# G is model.net (SiamFC's AlexNet by default; any SiamFC-family net by overriding model.net);
# D lives in the task. Only G is exported (model.export_module), as a score-map bundle.
defaults:
  - siamfc          # G, the input convention and the tracker settings are SiamFC's
  - _self_

family: alto
export_module: generator   # the checkpointed network siamtrack-export turns into the bundle
task:
  _target_: siamtrack.engine.tasks.alto.AltoTask
  _partial_: true
  discriminator:
    _target_: siamtrack.models.discriminator.PatchDiscriminator
    width: 1.0            # channel multiplier on Table 3.2's 64/128/256/512
    channels: [64, 128, 256, 512]
    strides: [2, 2, 1, 1]
    negative_slope: 0.2
  radius: 16.0            # logistic-label radius, search-crop pixels
  temperature: 1.0        # soft-argmax temperature on the response logits
  adv_weight: 1.0         # weight of -log D(G(z, x)) in L_G
  mse_weight: 1.0         # lambda: soft-location MSE, in response cells (pixels / stride)
  logistic_weight: 1.0    # SiamFC's balanced logistic loss on the response (0: off)
  real: search            # real patch: search (crop at the true centre) | exemplar
  patch_size: ${data.exemplar_size}   # patch side in search-crop pixels
  patch_resolution: null  # side D sees (null: patch_size)
  d_steps: 1              # D updates per batch
  g_steps: 1              # G updates per batch
  family: ${model.family}
hooks:
  adv_start:              # the adversarial term enters L_G from this step on (D trains from step 0)
    _target_: siamtrack.engine.hooks.AdversarialStart
    step: 0

"""The LORD style model's configuration: one strict pydantic model, kept in the model card."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator


class LordConfig(BaseModel):
    """Every setting of the style space (Stage 1 and 2) and of the driver.

    The defaults are the shipped model's; :meth:`tiny` is the configuration
    the tests train in seconds.
    """

    model_config = ConfigDict(extra="forbid")

    seed: int = Field(0, description="seed of every random draw in training")
    persons: list[str] | None = Field(None, description="labels to train on (default: every label not in "
                                      "population or eval_few_shot)")
    population: list[str] = Field(default_factory=list, description="labels trained on besides persons, "
                                  "to fill the style space between them: they get codes, but the in-loop "
                                  "figures neither drive them nor compare against them")
    # ---- style space (LORD): windows of the demonstrations in their last-known-pose frame
    window: int = Field(64, ge=4, description="frames per window X (the paper's 64)")
    stride: int = Field(2, ge=1, description="step between the starts of Stage-1/2 windows")
    style_dim: int = Field(16, ge=1, description="style code size")
    content_dim: int = Field(32, ge=1, description="content code size")
    gen_hidden: int = Field(256, ge=8, description="generator and encoder width")
    content_noise: float = Field(1.0, ge=0, description="std of the Gaussian noise on content codes (Stage 1)")
    content_l2: float = Field(1e-4, ge=0, description="activation penalty on content codes (Stage 1)")
    lr: float = Field(1e-3, gt=0, description="generator / encoder / driver learning rate (Adam)")
    content_lr_factor: float = Field(50.0, gt=0, description="content-code learning rate / generator's")
    style_lr_factor: float = Field(10.0, gt=0, description="style-code learning rate / generator's")
    stage1_epochs: int = Field(40, ge=1)
    stage2_epochs: int = Field(20, ge=1)
    stage2_weight: float = Field(10.0, ge=0, description="weight of each embedding term of Eq. 2")
    batch: int = Field(256, ge=8)
    # ---- driver: history + what the user sees -> next stick deflection (a distribution)
    history: int = Field(20, ge=2, description="control steps of history the driver sees")
    driver_hidden: int = Field(256, ge=8)
    driver_layers: int = Field(3, ge=1)
    components: int = Field(8, ge=1, description="Gaussian components per stick axis of the output head")
    sigma_min: float = Field(2e-3, gt=0, description="floor of the head's component sigmas [deflection]; "
                             "the synthetic persons' sigmas sit at it, and sampled at every step it is their "
                             "jitter (docs/style-model.md)")
    driver_epochs: int = Field(60, ge=1)
    hand_rows: int = Field(0, ge=0, description="a second driver trunk, the hand, that sees only the last N "
                           "history rows' speeds and deflections and the second half of the style code, its "
                           "outputs added to the first's, which sees the rest with the history's speeds and "
                           "deflections smoothed (nets.ComposedDriver; 0: one trunk, every shipped recipe so "
                           "far; docs/style-model-experiments.md, \"A path and a hand\")")
    hand_smoothing: int = Field(5, ge=1, description="with hand_rows: history rows of the causal mean over "
                                "which the first trunk sees the speeds and deflections")
    hand_hidden: int = Field(128, ge=8, description="with hand_rows: the hand trunk's width (two layers)")
    hand_dropout: float = Field(0.0, ge=0, lt=1, description="with hand_rows: the fraction of the driver's "
                                "training samples whose hand output is left out, so that the path alone has "
                                "to drive each person and the hand learns what the path cannot (0: always "
                                "on; docs/style-model-experiments.md, \"A hand that adds\")")
    hand_path_target: Literal["raw", "smoothed"] = Field(
        "raw", description="with hand_dropout: what a sample whose hand is left out is scored against: its "
        "own deflection (raw) or the causal mean over hand_smoothing rows of the deflections ending with it "
        "(smoothed), so that the path alone learns each person's path and the hand what moves about it")
    hand_noise: float = Field(0.0, ge=0, description="with hand_rows: std of extra noise on the hand's own "
                              "view of its rows' speeds and deflections in training (the path sees them "
                              "without it), so that the hand cannot just copy the last command (0: none)")
    joint_hold: bool = Field(False, description="the users' two stick axes hold, let go and move together: "
                             "one uniform decides both axes' release / hold / move class, each axis keeping "
                             "its own probabilities (head.sample; drawn apart, a laggy hand holds one "
                             "axis and moves the other in 28% of the steps, its person never: "
                             "docs/style-model.md)")
    speed_floor: bool = Field(False, description="the users never push the speed axis below the lowest "
                              "the person's demonstrations show (a trained person's: its training split, "
                              "kept in the card's speed_floor; a new person's: its K demonstrations): a "
                              "driver that draws a speed deflection a little under 0 near a stop backs the "
                              "chair up, which 14 of the 19 shipped training persons never do "
                              "(docs/style-model.md)")
    dagger_draws: Literal["per_axis", "as_users"] = Field(
        "per_axis", description="how the closed-loop rounds' LORD users draw: per_axis (each axis on its "
        "own, unclamped: every shipped recipe so far) or as_users (joint_hold and speed_floor as set)")
    rest_pad: float = Field(0.0, ge=0, le=60, description="[s] rest appended to each train demonstration "
                            "that ends at the goal (its last frame repeated, speeds and stick 0): a "
                            "recording keeps 1 s of rest, so a driver never sees a history all at rest "
                            "and twitches while it waits (docs/style-model-experiments.md, "
                            "\"Staying at rest\")")
    history_noise: float = Field(0.02, ge=0, description="std of the noise on history poses [m] / speeds")
    joystick_noise: float = Field(0.0, ge=0, description="std of the noise on the history's deflections "
                                  "(0.05 made every person hold the stick twice as often in the loop: "
                                  "the hold class needs the exact previous deflection)")
    clearance: bool = Field(False, description="the driver also sees the lidar: the free distance ahead in "
                            "the chair's corridor and the nearest hit (style_models.base.clearance; the "
                            "dataset must hold its clearance field: recorded by sctest demos generate, "
                            "imported from CSV clear_ahead/clear_near columns or a bag's --scan-topic)")
    clearance_dropout: float = Field(0.0, ge=0, lt=1, description="with clearance: the fraction of training "
                                     "samples whose clearance is hidden (a third input says whether it is "
                                     "seen), so that one model also fits a new person's code from "
                                     "demonstrations without the field (0: the field is required)")
    code_noise: float = Field(0.1, ge=0, description="std of the noise on the style code (x the codes' std)")
    driver_code_lr: float = Field(0.0, ge=0, description="learning rate of the person codes in the driver's "
                                  "epochs / lr (0: the Stage-1 codes stay as Stage 1 left them)")
    code_encoder_epochs: int = Field(0, ge=0, description="epochs of a copy of the style encoder fitted, "
                                     "last, to the codes as the driver left them (0: none; lord:demos then "
                                     "starts from the style encoder, which predicts the Stage-1 codes)")
    # ---- closed-loop rounds (DAgger) with the demonstrators as experts (style_models.lord.dagger)
    dagger_rounds: int = Field(0, ge=0, description="rounds of driving the training scenes with the LORD "
                               "users and training the driver on their demonstrators' answers (0: none; "
                               "needs re-runnable synthetic demonstrators)")
    dagger_epochs: int = Field(15, ge=1, description="driver epochs after each closed-loop round")
    dagger_scenes: int = Field(30, ge=1, description="training scenes driven per person and round "
                               "(the first N)")
    dagger_lr: float = Field(0.5, gt=0, description="driver learning rate in the closed-loop rounds / lr")
    dagger_near: float = Field(1.0, gt=0, description="keep the closed-loop samples within this distance of "
                               "the goal [m] (where the creep is; farther the answers only add spread)")
    dagger_axes: Literal["both", "jx"] = Field("jx", description="stick axes the closed-loop answers teach "
                                               "(jx: speed only; the turn axis stays the demonstrations')")
    # ---- evaluation after training (in the pybullet loop, on held-out scenes)
    eval_seeds: int = Field(2, ge=0, description="seeds per held-out scene and person (0: no in-loop figures)")
    eval_few_shot: list[str] = Field(default_factory=list, description="unseen labels for the few-shot figure")
    eval_k: int = Field(3, ge=1, description="demonstrations per unseen person in the few-shot figure")
    eval_scenes: int = Field(4, ge=1, description="held-out scenes driven in the in-loop figures (the first N)")

    @model_validator(mode="after")
    def _dropout_needs_clearance(self) -> LordConfig:
        if self.clearance_dropout > 0 and not self.clearance:
            raise ValueError(f"clearance_dropout {self.clearance_dropout} hides an input the driver does not "
                             "have: set clearance: true with it, or clearance_dropout: 0")
        return self

    @model_validator(mode="after")
    def _hand_fits(self) -> LordConfig:
        if self.hand_rows > self.history:
            raise ValueError(f"hand_rows {self.hand_rows} is more rows than the history has (history "
                             f"{self.history}): set hand_rows between 1 and {self.history}, or 0 for one "
                             "trunk")
        if self.hand_path_target != "raw" and not self.hand_dropout:
            raise ValueError(f"hand_path_target {self.hand_path_target!r} scores the samples whose hand is "
                             "left out, and hand_dropout 0 leaves none out: set hand_dropout (e.g. 0.5) with "
                             "it, or hand_path_target: raw")
        for name in ("hand_dropout", "hand_noise"):
            if getattr(self, name) and not self.hand_rows:
                raise ValueError(f"{name} {getattr(self, name)} acts on the hand trunk, which a driver with "
                                 f"hand_rows 0 does not have: set hand_rows (e.g. 10) with it, or {name}: 0")
        if self.hand_rows and self.style_dim < 2:
            raise ValueError(f"hand_rows needs a style code of 2 or more to cut in halves (style_dim "
                             f"{self.style_dim})")
        return self

    @property
    def clearance_optional(self) -> bool:
        """The driver is told whether the clearance is seen (``clearance_dropout`` > 0)."""
        return self.clearance_dropout > 0

    @classmethod
    def tiny(cls, **kw: object) -> LordConfig:
        """A configuration that trains on a few short episodes in seconds (tests)."""
        base = dict(window=16, stride=2, style_dim=8, content_dim=8, gen_hidden=64, stage1_epochs=60,
                    stage2_epochs=60, batch=64, history=10, driver_hidden=64, driver_layers=2, components=4,
                    driver_epochs=80, eval_seeds=0, lr=2e-3)
        base.update(kw)
        return cls.model_validate(base)


#: The settings of how a trained model's users draw, not of its training (the closed-loop rounds draw per axis
#: unless ``dagger_draws: as_users``): ``sctest train lord --evaluate-only --set KEY=VALUE`` changes them on a
#: trained model's card.
USE_FIELDS = ("joint_hold", "speed_floor")

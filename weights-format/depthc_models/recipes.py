"""Training recipes: a network with its configuration, its loss, optimiser, learning-rate schedule,
batch size, crop, epochs and dataset, each named after its paper and section.

    from depthc_models import recipes
    r = recipes.get("eirnet")
    net = r.build()
    total, terms = r.loss(r.forward(net, batch), batch)
    opt = r.optimizer(net.parameters()); sched = r.schedule(opt)   # sched.step() once per epoch

``FACTS`` of a recipe are what its paper states; ``CHOICES`` what the paper leaves open and this
package chose, with the section that leaves it open. The losses are those of the modules as they
stand (``losses``, ``m2g_losses``, ``hfd_losses``); issues 23–26 bring each network and loss to its
paper, and their recipes with them.

Every masked mean in a loss goes through :func:`depthc_models.losses.masked_mean`, which under
``torch.distributed`` divides by the pixel count of the *global* batch, so that data-parallel
training computes the same gradient as one process with the whole batch (README, "Training").
"""

from dataclasses import dataclass, field

import torch

from . import losses


class RecipeError(ValueError):
    """An unknown recipe name or option."""


@dataclass
class Recipe:
    name: str
    paper: str
    summary: str
    inputs: tuple            # the network's inputs, in forward order (the engine's input names)
    dataset: str             # default dataset kind (depthc_models.data.KINDS)
    batch_size: int
    crop: tuple              # (H, W) of the training crop
    epochs: int
    lr: float
    spatial_multiple: int    # H and W of the exported graph are padded to this
    facts: dict = field(default_factory=dict)
    choices: dict = field(default_factory=dict)
    options: dict = field(default_factory=dict)   # --set KEY=VALUE, with their defaults

    # --- what a recipe must say -------------------------------------------------------------------
    def build(self):
        raise NotImplementedError

    def loss(self, outputs, batch):
        """``(total, {term: value})``."""
        raise NotImplementedError

    def optimizer(self, params):
        return torch.optim.Adam(params, lr=self.lr)

    def schedule(self, opt):
        return torch.optim.lr_scheduler.StepLR(opt, step_size=10, gamma=0.5)

    # --- what most recipes share ------------------------------------------------------------------
    def forward(self, net, batch):
        """The network's outputs as a dict of tensors."""
        out = net(*(batch[k] for k in self.inputs))
        return out if isinstance(out, dict) else {"depth": out}

    def export_outputs(self):
        """``output_names`` for ``depthc_torch.export`` (None: the dict's keys)."""
        return None

    def prepare_export(self, net):
        """The module to export (eval mode, training-only outputs off)."""
        return net.eval()

    def trained_module(self, net):
        """The module whose forward a training step calls (``forward`` gets it, the trainer wraps it
        in DistributedDataParallel): the network, or the part of it one stage trains."""
        return net

    def aux_modules(self):
        """Modules trained beside the network (a discriminator), saved in the checkpoint."""
        return {}

    def after_step(self, outputs, batch):
        """Called after the network's optimiser step (a discriminator's own step); extra terms."""
        return {}

    def configure(self, **options):
        unknown = sorted(set(options) - set(self.options))
        if unknown:
            raise RecipeError(f"recipe {self.name}: unknown option(s) {unknown}; it has {sorted(self.options)}")
        for k, v in options.items():
            default = self.options[k]
            self.options[k] = type(default)(v) if default is not None and not isinstance(v, type(default)) else v
        return self

    def describe(self):
        return {"name": self.name, "paper": self.paper, "summary": self.summary, "dataset": self.dataset,
                "batch_size": self.batch_size, "crop": list(self.crop), "epochs": self.epochs, "lr": self.lr,
                "facts": self.facts, "choices": self.choices, "options": self.options}


# --- EIR-Net ---------------------------------------------------------------------------------------

class EIRNetRecipe(Recipe):
    def build(self):
        from . import eirnet

        return eirnet.build(self.options["config"], width=self.options["width"])

    def loss(self, outputs, batch):
        l1 = losses.masked_l1(outputs["depth"], batch["gt_depth"])
        return l1, {"l1": l1}

    def optimizer(self, params):
        return torch.optim.Adam(params, lr=self.lr, betas=(0.9, 0.99))

    def schedule(self, opt):
        return torch.optim.lr_scheduler.StepLR(opt, step_size=3, gamma=0.1)


# --- NNNet -------------------------------------------------------------------------------------------

class _NNNetBranch1(torch.nn.Module):
    """NNNet's branch 1 (``NNNet.branch1``) as a module of its own layers, shared with the network."""

    def __init__(self, net):
        super().__init__()
        self.geometry, self.normal_branch = net.geometry, net.normal_branch

    def forward(self, sparse_depth, rgb, intrinsics):
        from . import nnnet

        return nnnet.NNNet.branch1(self, sparse_depth, rgb, intrinsics)


class NNNetRecipe(Recipe):
    def build(self):
        from . import nnnet

        return nnnet.NNNet()

    def trained_module(self, net):
        # stage 1 trains branch 1 alone: a module of just its layers, so that DDP hooks its forward
        # and sees no unused parameters (the depth branch's)
        return _NNNetBranch1(net) if self.options["stage"] == 1 else net

    def forward(self, net, batch):
        args = [batch[k] for k in self.inputs]
        if self.options["stage"] == 1:
            return {"normals": net(*args)}
        return net(*args)

    def loss(self, outputs, batch):
        gt = batch["gt_depth"]
        if self.options["stage"] == 1:
            n = losses.nnnet_stage1_loss(outputs["normals"], gt)
            return n, {"normal_l2": n}
        d = losses.masked_l2(outputs["depth"], gt)
        n = losses.normal_loss(outputs["normals"], gt)
        total = losses.NNNET_LAMBDA_DEPTH * d + losses.NNNET_LAMBDA_NORMAL * n
        return total, {"depth_l2": d, "normal_l2": n}


# --- M²G-Net -----------------------------------------------------------------------------------------

class M2GRecipe(Recipe):
    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self._disc = None
        self._disc_opt = None

    def build(self):
        from . import m2g

        return m2g.M2GNet(cnum=self.options["cnum"], with_coarse=True)

    def aux_modules(self):
        from . import m2g_losses

        if self._disc is None:
            self._disc = m2g_losses.PatchDiscriminator()
            self._disc_opt = torch.optim.Adam(self._disc.parameters(), lr=self.lr)
        return {"discriminator": self._disc, "discriminator_optimizer": self._disc_opt}

    def loss(self, outputs, batch):
        from . import m2g_losses

        disc = self.aux_modules()["discriminator"]
        for p in disc.parameters():
            p.requires_grad_(False)  # the generator's step leaves the discriminator alone
        total, parts = m2g_losses.generator_loss(outputs, batch["gt_range_image"], batch["dynamic_mask"], disc)
        for p in disc.parameters():
            p.requires_grad_(True)
        return total, parts

    def after_step(self, outputs, batch):
        from . import m2g_losses

        aux = self.aux_modules()
        d_loss = m2g_losses.discriminator_loss(outputs, batch["gt_range_image"], batch["dynamic_mask"],
                                               aux["discriminator"])
        aux["discriminator_optimizer"].zero_grad()
        d_loss.backward()
        dist = torch.distributed
        if dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1:
            # not wrapped in DDP: average its gradients by hand, as DDP does the network's
            for p in aux["discriminator"].parameters():
                if p.grad is not None:
                    dist.all_reduce(p.grad)
                    p.grad /= dist.get_world_size()
        aux["discriminator_optimizer"].step()
        return {"discriminator": d_loss}

    def forward(self, net, batch):
        return net(batch["range_image"], batch["dynamic_mask"])

    def prepare_export(self, net):
        net.with_coarse = False
        return net.eval()


# --- HFD-Teacher's student ----------------------------------------------------------------------------

class HFDRecipe(Recipe):
    def __init__(self, *a, encoder="vits", **k):
        super().__init__(*a, **k)
        self.encoder = encoder
        self._teacher = None

    def build(self):
        from . import hfd

        return hfd.HFDStudent(encoder=self.encoder, max_depth=self.options["max_depth"])

    def teacher(self, device):
        """The frozen Depth Anything V2 teacher: ``teacher=PATH`` (a DAv2 state dict of
        ``teacher_encoder``); without it seeded random weights, which exercise the recipe only."""
        if self._teacher is None:
            from . import checkpoints, dav2

            t = dav2.DepthAnythingV2(encoder=self.options["teacher_encoder"])
            path = self.options["teacher"]
            if path:
                state = checkpoints.load_state_dict(path)
                t.load_state_dict({k: torch.as_tensor(v) for k, v in state.items()})
            self._teacher = t.eval().requires_grad_(False)
        return self._teacher.to(device)

    def forward(self, net, batch):
        out = {"depth": net(batch["rgb"], batch["sparse_depth"])}
        with torch.no_grad():
            out["teacher_disparity"] = self.teacher(batch["rgb"].device)(batch["rgb"].to(out["depth"].dtype))
        return out

    def loss(self, outputs, batch):
        from . import hfd_losses

        return hfd_losses.total_loss([outputs["depth"]], batch["gt_depth"], outputs["teacher_disparity"],
                                     batch["sparse_depth"], max_depth=self.options["max_depth"],
                                     topo=bool(self.options["topo"]))

    def export_outputs(self):
        return ["depth"]


# --- the table -----------------------------------------------------------------------------------------

def _eirnet():
    return EIRNetRecipe(
        name="eirnet", paper="EIR-Net, §3.1 (implementation details)",
        summary="unguided EIR-Net, masked L1 on KITTI, Adam(0.9, 0.99) lr 0.01 ×0.1 every 3 epochs",
        inputs=("sparse_depth",), dataset="kitti", batch_size=4, crop=(352, 1216), epochs=12, lr=0.01,
        spatial_multiple=8,
        facts={"optimiser": "Adam, beta1 0.9, beta2 0.99", "lr": "0.01, decayed ×0.1 every 3 epochs",
               "loss": "L1 (PNCNN's setup, §3.1: 'we refer to the network parameters ... of PNCNN')",
               "hardware": "one GTX 2080 Ti"},
        choices={"batch size": "not given (§3.1): 4", "epochs": "not given (§3.1): 12 (four decays)",
                 "crop": "not given: KITTI's bottom-centre 352x1216 (the val_selection_cropped frame)"},
        options={"config": "final", "width": 32})


def _nnnet(stage):
    facts = {"batch size": "8 on two V100s (§IV.A.3)", "crop": "bottom 320x1216 (§IV.A.3)",
             "schedule": "lr halved every 10 epochs (§IV.A.3)"}
    if stage == 1:
        facts.update({"lr": "0.02 (§IV.A.3)", "epochs": "30 (§IV.A.3)",
                      "what trains": "the two-branch fusion network without the refinement (§IV.A.3)"})
        choices = {"optimiser": "not given (§IV.A.3): Adam",
                   "loss": "the module's stage-1 loss (branch 1, new-normal L2); issue 24 brings eq. 2"}
        epochs, lr = 30, 0.02
    else:
        facts.update({"epochs": "45 (§IV.A.3)", "loss": "the refined depth only (§IV.A.3, eq. 3)"})
        choices = {"optimiser": "not given (§IV.A.3): Adam",
                   "lr": "stage 2's initial lr not given (§IV.A.3): 0.005, where stage 1 ends",
                   "loss": "the module's stage-2 loss (0.8 depth + 0.2 normals); issue 24 brings eq. 3"}
        epochs, lr = 45, 0.005
    return NNNetRecipe(
        name=f"nnnet-stage{stage}", paper="NNNet, §IV.A.3 (training details), §III.D (losses)",
        summary=f"NNNet training stage {stage}", inputs=("sparse_depth", "rgb", "intrinsics"), dataset="kitti",
        batch_size=8, crop=(320, 1216), epochs=epochs, lr=lr, spatial_multiple=32, facts=facts, choices=choices,
        options={"stage": stage})


def _m2g():
    return M2GRecipe(
        name="m2g", paper="M²G-Net, §IV-A (implementation details), §III-D (losses)",
        summary="M²G-Net range + intensity inpainting, Adam lr 1e-4, hinge-GAN discriminator",
        inputs=("range_image", "dynamic_mask"), dataset="range", batch_size=8, crop=(64, 1024), epochs=100,
        lr=1e-4, spatial_multiple=4,
        facts={"optimiser": "Adam lr 1e-4 (§IV-A)", "batch size": "8 (§IV-A)", "epochs": "100 (§IV-A)",
               "loss weights": "λ1..λ7 = 1.0, 0.5, 0.05, 0.1 / 1.0, 0.2, 0.1 (§IV-A); issue 25 brings them"},
        choices={"schedule": "none given (§IV-A): constant lr",
                 "crop": "the dataset's range-image height; 1024 columns, random",
                 "discriminator optimiser": "not given: Adam lr 1e-4"},
        options={"cnum": 38})


def _hfd(encoder):
    return HFDRecipe(
        name=f"hfd-{encoder}", paper="HFD-Teacher, §4.2 (implementation details)",
        summary=f"HFD-Teacher student ({encoder}), distilled from a frozen DAv2 ViT-L teacher",
        inputs=("rgb", "sparse_depth"), dataset="nyu", batch_size=8, crop=(224, 294), epochs=50, lr=5e-4,
        spatial_multiple=14, encoder=encoder,
        facts={"optimiser": "Adam lr 5e-4, beta1 0.9, beta2 0.999 (§4.2)", "teacher": "frozen DAv2 ViT-L (§4.2)",
               "batch size": "8 per GPU on NYUD-v2, 4 on KITTI-DC (§4.2)", "epochs": "50 (§4.2)",
               "sparse sampling": "NLSPN's (§4.2): 500 random points on NYU"},
        choices={"schedule": "not given (§4.2): constant lr (StepLR with gamma 1)",
                 "crop": "228x304 NYU crop reduced to 224x294, multiples of the patch size 14",
                 "teacher weights": "not shipped: teacher=PATH to a DAv2 ViT-L state dict; without one a seeded "
                                    "random teacher, which only exercises the recipe"},
        options={"teacher": "", "teacher_encoder": "vitl", "max_depth": 10.0, "topo": 1})


def _constant(opt):
    return torch.optim.lr_scheduler.StepLR(opt, step_size=1, gamma=1.0)


_FACTORIES = {"eirnet": _eirnet, "nnnet-stage1": lambda: _nnnet(1), "nnnet-stage2": lambda: _nnnet(2),
              "m2g": _m2g, "hfd-vits": lambda: _hfd("vits"), "hfd-vitb": lambda: _hfd("vitb"),
              "hfd-vitl": lambda: _hfd("vitl")}
NAMES = tuple(_FACTORIES)


def get(name, **options):
    """A fresh recipe object (``options``: its ``--set`` options)."""
    try:
        r = _FACTORIES[name]()
    except KeyError:
        raise RecipeError(f"no recipe named {name!r}; known: {', '.join(NAMES)}") from None
    if isinstance(r, (M2GRecipe, HFDRecipe)):
        r.schedule = _constant
    return r.configure(**options)

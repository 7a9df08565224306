"""Offline datasets: behaviour-policy collection, the HDF5 dataset file, its card and checks.

Public API (``docs/datasets.md`` is the user guide):

- :class:`OfflineDataset`: the arrays (Minari / D4RL names) and metadata;
  ``dataset.env_config`` is the :class:`~riskmarl.envs.EnvConfig` it was collected in.
- :func:`load_dataset` ``(path, expected_env=None)``: read and validate (raises
  :class:`~riskmarl.errors.DatasetError`); :func:`save_dataset` ``(dataset, path)``: atomic write.
- :func:`collect_dataset` ``(env_config, out, behaviour="online-dqn", fraction=None, start=None,
  episodes=300, seed=0, progress=True, **behaviour_options) -> Path``: the dataset, then (online-dqn,
  replay) the behaviour policy beside it, both atomically (a full disk raises
  :class:`~riskmarl.errors.StorageError`, the previous files intact).
- :func:`collect_pz_dataset` ``(env, out, behaviour="online-dqn", fraction=None, start=None,
  episodes=300, seed=0, progress=True, **behaviour_options) -> Path``: the same behaviours in a
  PettingZoo env (:mod:`riskmarl.data.pz_collect`, ``env`` a :class:`~riskmarl.envs.pz.PZEnvSpec`),
  with ``num_envs`` copies stepped together; :func:`check_pz_env` ``(source, found, expected)``
  refuses a dataset of another PettingZoo env or package version (``docs/environments.md``).
- :func:`printable` ``(value, limit=200)``: a value from a file's metadata, escaped and cut for a terminal.
- :func:`behaviour_policy_path` ``(dataset_path)``: where ``online-dqn`` saves its final networks.
- :func:`dataset_card` / :func:`format_card`: the dataset's statistics.
- :func:`import_published_csv` ``(source, scenario="paper-2uav", *, fmt="published-csv", **overrides)``:
  a published-code CSV dataset, every row checked against the scenario's model, as an
  :class:`OfflineDataset` (raises :class:`~riskmarl.errors.DatasetError` naming the first bad row).
- Named datasets (:mod:`riskmarl.data.registry`): :func:`resolve_dataset` ``(text) -> Path`` (an
  existing path, else a registered name ``NAMESPACE/NAME-vN``; :func:`load_dataset` calls it),
  :func:`registered_path` ``(name)``, :func:`dataset_root` (``$RISKMARL_DATASETS`` or
  ``~/.riskmarl/datasets``), :func:`list_datasets` and :func:`list_cache` ``(folder)`` (card summaries,
  :mod:`riskmarl.data.catalog`).
"""

from riskmarl.data.card import dataset_card, format_card
from riskmarl.data.catalog import list_cache, list_datasets
from riskmarl.data.collect import BEHAVIOURS, behaviour_policy_path, collect_dataset, slice_rows
from riskmarl.data.dataset import (
    OfflineDataset,
    arrays_sha256,
    check_pz_env,
    load_dataset,
    save_dataset,
)
from riskmarl.data.online_dqn import OnlineDQNConfig
from riskmarl.data.published import import_published_csv
from riskmarl.data.pz_collect import collect_pz_dataset
from riskmarl.data.registry import (
    dataset_root,
    registered_names,
    registered_path,
    resolve_dataset,
)

__all__ = [
    "BEHAVIOURS",
    "OfflineDataset",
    "OnlineDQNConfig",
    "arrays_sha256",
    "behaviour_policy_path",
    "check_pz_env",
    "collect_dataset",
    "collect_pz_dataset",
    "dataset_card",
    "dataset_root",
    "format_card",
    "import_published_csv",
    "list_cache",
    "list_datasets",
    "load_dataset",
    "registered_names",
    "registered_path",
    "resolve_dataset",
    "save_dataset",
    "slice_rows",
]

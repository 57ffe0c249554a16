# References of the replication article (Hayagriva YAML, read by typst's bibliography).
# The sliding-mode sources are cited as the thesis's reference list gives them.
ahmad2005:
  type: thesis
  title: An Observer Design for Active Suspension System
  author: "Ahmad, Adizul"
  date: 2005-11
  organization: Universiti Teknologi Malaysia, Faculty of Electrical Engineering
  publisher: Universiti Teknologi Malaysia
  note: M.Eng. project report (Electrical - Mechatronics & Automatic Control)
pythoncontrol:
  type: article
  title: The Python Control Systems Library (python-control)
  author: ["Fuller, Sawyer", "Greiner, Ben", "Moore, Jason", "Murray, Richard", "van Paassen, René", "Yorke, Rory"]
  date: 2021
  parent:
    type: proceedings
    title: 60th IEEE Conference on Decision and Control (CDC)
    page-range: 4875-4881
steegen2016:
  type: article
  title: Increasing transparency through a multiverse analysis
  author: ["Steegen, Sara", "Tuerlinckx, Francis", "Gelman, Andrew", "Vanpaemel, Wolf"]
  date: 2016
  page-range: 702-712
  parent:
    type: periodical
    title: Perspectives on Psychological Science
    volume: 11
    issue: 5
iso8608:
  type: report
  title: "ISO 8608: Mechanical vibration — Road surface profiles — Reporting of measured data"
  author: International Organization for Standardization
  date: 2016
iso2631:
  type: report
  title: "ISO 2631-1: Mechanical vibration and shock — Evaluation of human exposure to whole-body vibration — Part 1: General requirements"
  author: International Organization for Standardization
  date: 1997
corless1998:
  type: article
  title: State and input estimation for a class of uncertain systems
  author: ["Corless, Martin", "Tu, Jay"]
  date: 1998
  page-range: 757-764
  parent:
    type: periodical
    title: Automatica
    volume: 34
    issue: 6
sam2004:
  type: thesis
  title: Modeling and Control of Active Suspension System Using PI Sliding Mode Control
  author: "Md Sam, Yahaya"
  date: 2004
  organization: Universiti Teknologi Malaysia
  publisher: Universiti Teknologi Malaysia
  note: PhD thesis
sam2003:
  type: article
  title: A Class of Proportional Integral Sliding Mode Control with Application to Active Suspension System
  author: ["Md Sam, Yahaya", "Osman, Johari Halim Shah", "Abd Ghani, Mohd Ruddin"]
  date: 2003
  page-range: 217-223
  parent:
    type: periodical
    title: System and Control Letters
sam2002:
  type: article
  title: A Class Of Sliding Mode Control for Mismatched Uncertain Systems
  author: ["Md Sam, Yahaya", "Osman, Johari Halim Shah", "Abd Ghani, Mohd Ruddin"]
  date: 2002
  page-range: 31-34
  parent:
    type: proceedings
    title: Student Conference On Research and Development Proceedings (SCOReD 2002), Shah Alam, Malaysia
yoshimura2001:
  type: article
  title: Construction of an Active Suspension System of a Quarter Car Model Using the Concept of Sliding Mode Control
  author: ["Yoshimura, T.", "Kume, A.", "Kurimoto, M.", "Hino, J."]
  date: 2001
  page-range: 187-199
  parent:
    type: periodical
    title: Journal of Sound and Vibration
yoshimura2002:
  type: article
  title: Active Suspension System of One-Wheel Car Models Using The Sliding Mode Control with VSS Observer
  author: ["Yoshimura, T.", "Matumura, S.", "Kurimoto, M.", "Hino, J."]
  date: 2002
  parent:
    type: periodical
    title: International Journal of Vehicle Autonomous Systems
    volume: 1
    issue: 1
edwards1998:
  type: book
  title: "Sliding Mode Control: Theory and Applications"
  author: ["Edwards, Christopher", "Spurgeon, Sarah K."]
  date: 1998
  publisher: Taylor & Francis
  location: London
utkin1999:
  type: book
  title: Sliding Mode Control in Electromechanical Systems
  author: ["Utkin, Vadim", "Guldner, Jurgen", "Shi, Jingxin"]
  date: 1999
  publisher: Taylor & Francis
